"""Learner service: policy search over rollouts done by remote workers."""
