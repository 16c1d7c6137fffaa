"""Alembic migrations of the service's database (run by grader.service.migrate; `env.py` is Alembic's entry,
`versions/` holds one file per revision). A package so that a wheel install ships it."""
