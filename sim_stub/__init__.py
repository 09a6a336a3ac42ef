"""The world outside the robot: maps, obstacles, kinematics, sensors, the Gymnasium environment."""
