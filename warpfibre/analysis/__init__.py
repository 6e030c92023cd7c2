"""warpfibre.analysis"""
