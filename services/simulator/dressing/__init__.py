"""The dressing world (MuJoCo): a dual-arm robot puts a T-shirt on a mannequin; see env.DressingWorld."""
