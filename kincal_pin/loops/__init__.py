"""Closed loops: definitions in the description, closure on Pinocchio constraint models,
closed-form inverse kinematics (four-bar, RUS wrist, PUS legs)."""
