"""The paper's experiment and its extensions: configuration, cells, runner, tables."""
