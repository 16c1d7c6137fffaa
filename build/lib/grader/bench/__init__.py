"""`grader bench`: what accuracy costs in time, over a corpus passed in."""
