"""RL-RCO drone companion: learned sparse-GP dynamics and real-time constrained trajectory
optimization over MAVLink (Andersson, Heintz, Doherty, AAAI 2015). See README "Layout" for the
rooms and the dependency rule."""
