"""warpfibre.scene"""
