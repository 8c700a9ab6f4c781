"""hybrid_leader package."""
