"""Estimator: the cloth state (topology coordinates, markers) from perception's depth features, by a shared GP-LVM."""
