"""runtime: the follower driven by a command source (an oracle replay now, learned policies later)."""
