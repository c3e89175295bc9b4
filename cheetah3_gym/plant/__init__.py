"""The robot: parameters, kinematics, rotations, the MuJoCo and Pinocchio models of the same
robot, the multi-rate simulator, actuators and sensors, power, and the ground-truth episode
metrics. The plant imports nothing above it: neither the controllers nor Gymnasium.
"""
