"""skyroute.perception"""
