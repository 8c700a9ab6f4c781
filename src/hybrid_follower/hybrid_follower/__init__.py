"""hybrid_follower package."""
