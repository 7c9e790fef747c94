"""LeRobot policies of this project."""
