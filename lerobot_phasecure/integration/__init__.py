"""How LeRobot finds this package: plugin discovery and the lerobot-train dataset filter."""
