"""The ``dex_grasp`` skill family: one floating multi-finger hand (the Allegro hand)."""
