"""Reading and writing files: the edges of skyroute (the core works on arrays)."""
