"""Gait planning for the Valet biped: walk parameters in, footsteps, CoM, ZMP, swing-foot and joint trajectories out."""
