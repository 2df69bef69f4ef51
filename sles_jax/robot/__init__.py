"""The robot side (thesis 4.1, 5.1): a trained policy as a NumPy callable, served over UDP, exported to C."""
