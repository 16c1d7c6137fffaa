"""Foundation: typed errors, the stage timer, TOML reading, where package data lives. Imports nothing of grader."""
