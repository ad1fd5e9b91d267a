"""Learning: the shared policy (Table II), the PPO learner, the algorithm loop and its env runners."""
