"""`python -m grader ...`: the `grader` command (grader.cli.main)."""

from grader.cli.main import main

main()
