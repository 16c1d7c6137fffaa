"""The grading pipeline: mistakes, diagnosis, model matching, scores for one submission."""
