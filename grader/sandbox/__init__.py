"""Worker processes that run untrusted work under a time limit, a memory limit and crash isolation.

Generic: it imports only grader.core. Its default worker state (a GL context and renderer) is named, not imported:
grader.engine.worker, which the spawned workers import.
"""
