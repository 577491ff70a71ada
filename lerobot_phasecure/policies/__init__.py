"""Policies this package adds to LeRobot. Importing a policy's configuration module
registers its type with LeRobot's policy factory."""
