"""The pose-tracking MDP terms: commands, observations, rewards, terminations, events."""
