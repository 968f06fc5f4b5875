"""``bi_dex_grasp``: two floating multi-finger hands (see :mod:`.skill`)."""
