"""Worker processes that run untrusted GL work under a time limit, a memory limit and crash isolation."""
