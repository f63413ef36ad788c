"""skyroute.planning"""
