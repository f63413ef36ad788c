"""skyroute.experiments"""
