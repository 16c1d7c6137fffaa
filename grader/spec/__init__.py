"""Scene and assignment files validated into typed, immutable objects at the edge."""
