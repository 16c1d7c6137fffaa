"""A class at once: batch grading, exports (Gradescope, PrairieLearn, JUnit, CSV), insights, HTML reports."""
