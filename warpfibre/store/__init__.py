"""warpfibre.store"""
