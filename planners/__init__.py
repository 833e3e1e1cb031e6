"""Planning level: trajectories in task and joint space, time scaling, stiffness ramps."""
