"""The walking world (MuJoCo): the 21-DOF small biped of common.biped on a flat floor; see env.WalkingWorld."""
