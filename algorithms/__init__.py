"""The thesis's M (learners), E (exploration) and RM (replay memories), as pure functions."""
