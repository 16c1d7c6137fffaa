"""Scale-out mode: claim leases, publication times, an index for finished results, images in the database.

- submissions.lease_until: until when the current claim holds (renewed by the grading process); an expired
  lease is queued again, so several API processes and remote workers can share one database.
- submissions.published_at: when the submission was handed to the broker (committed-but-never-published
  ones are found by it being NULL).
- ix_submissions_finished on submissions.finished_at (the /metrics grading latency reads new results by it).
- image_blobs(path, data): PNG bytes when GRADER_IMAGE_STORE=database.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-16
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0003"
down_revision: str | Sequence[str] | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    # Nullable columns: SQLite adds them with ALTER TABLE ADD COLUMN (no copy of the table), PostgreSQL too.
    op.create_table(
        "image_blobs",
        sa.Column("path", sa.String(length=400), nullable=False),
        sa.Column("data", sa.LargeBinary(), nullable=False),
        sa.PrimaryKeyConstraint("path"),
    )
    with op.batch_alter_table("submissions") as batch:
        batch.add_column(sa.Column("lease_until", sa.DateTime(), nullable=True))
        batch.add_column(sa.Column("published_at", sa.DateTime(), nullable=True))
        batch.create_index("ix_submissions_finished", ["finished_at"])


def downgrade() -> None:
    with op.batch_alter_table("submissions") as batch:
        batch.drop_index("ix_submissions_finished")
        batch.drop_column("published_at")
        batch.drop_column("lease_until")
    op.drop_table("image_blobs")
