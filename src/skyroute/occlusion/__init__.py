"""skyroute.occlusion"""
