"""The pairwise skills, insertion and hanging: an active object carried to a passive one."""
