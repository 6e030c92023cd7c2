"""warpfibre.model"""
