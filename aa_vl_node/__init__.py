"""Grounding node: loads an asset and returns the anchors actions are generated on."""
