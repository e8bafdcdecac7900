"""Experiments: the RL-RCO agent (Algorithm 1) on the cart pole, and the quadrotor's
collect -> train -> fly pipeline on the SITL."""
