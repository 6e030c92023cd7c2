"""warpfibre.solve"""
