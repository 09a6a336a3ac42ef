"""Offline learning: the Algorithm 2 dataset, the perceptron, Q-learning and PQLF."""
