"""The HTTP grading service (`grader serve`): submissions through a durable database queue, graded in the
engine's sandboxed workers, results and images served back with access control. See docs/service.md.

Modules: `config` (settings from the environment), `db` (engine and sessions), `models` (tables), `migrate`
(the schema's revision: `migrations/`, upgraded at start), `security` (tokens), `catalog` (the built-in
assignments and profiles a submission may name), `storage` (image files), `queue` (the grading threads),
`limits` (rate limit, body size), `errors` (JSON error answers), `deps` (FastAPI dependencies), `schemas` (API
bodies), `routes/` (one router per resource), `app` (builds the app), `cli` (`grader serve`, `grader students`).
"""
