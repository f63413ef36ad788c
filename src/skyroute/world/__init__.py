"""skyroute.world"""
