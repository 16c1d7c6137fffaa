"""Baseline: the schema of release 0.1.0, which made its tables with `Base.metadata.create_all`.

A database made by that release (these tables, no alembic_version table) is stamped with this revision by
grader.service.migrate when its tables and columns match (LEGACY_COLUMNS there), then upgraded like any other.
Types are the plain SQLAlchemy ones the models' columns use in the database (UTCDateTime is a DateTime).

Revision ID: 0001
Revises:
Create Date: 2026-12-16
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0001"
down_revision: str | Sequence[str] | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "students",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=100), nullable=False),
        sa.Column("token_hash", sa.String(length=64), nullable=False),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("name"),
        sa.UniqueConstraint("token_hash"),
    )
    op.create_table(
        "submissions",
        sa.Column("id", sa.String(length=32), nullable=False),
        sa.Column("student_id", sa.Integer(), nullable=True),
        sa.Column("assignment", sa.String(length=100), nullable=False),
        sa.Column("profile", sa.String(length=100), nullable=False),
        sa.Column("vertex_source", sa.Text(), nullable=False),
        sa.Column("fragment_source", sa.Text(), nullable=False),
        sa.Column("vertex_name", sa.String(length=200), nullable=False),
        sa.Column("fragment_name", sa.String(length=200), nullable=False),
        sa.Column("status", sa.String(length=20), nullable=False),
        sa.Column("score", sa.Float(), nullable=True),
        sa.Column("attempts", sa.Integer(), nullable=False),
        sa.Column("claimed_by", sa.String(length=100), nullable=True),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.Column("claimed_at", sa.DateTime(), nullable=True),
        sa.Column("finished_at", sa.DateTime(), nullable=True),
        sa.ForeignKeyConstraint(["student_id"], ["students.id"]),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_index("ix_submissions_assignment", "submissions", ["assignment"])
    op.create_index("ix_submissions_queue", "submissions", ["status", "created_at"])
    op.create_index("ix_submissions_student", "submissions", ["student_id", "status"])
    op.create_table(
        "image_files",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("submission_id", sa.String(length=32), nullable=False),
        sa.Column("scene", sa.String(length=100), nullable=False),
        sa.Column("kind", sa.String(length=20), nullable=False),
        sa.Column("path", sa.String(length=400), nullable=False),
        sa.Column("size_bytes", sa.Integer(), nullable=False),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("submission_id", "scene", "kind", name="uq_image_files_scene_kind"),
        sa.ForeignKeyConstraint(["submission_id"], ["submissions.id"]),
    )
    op.create_index("ix_image_files_submission_id", "image_files", ["submission_id"])
    op.create_table(
        "results",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("submission_id", sa.String(length=32), nullable=False),
        sa.Column("attempt", sa.Integer(), nullable=False),
        sa.Column("data", sa.JSON(), nullable=False),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("submission_id", name="uq_results_submission"),
        sa.ForeignKeyConstraint(["submission_id"], ["submissions.id"]),
    )


def downgrade() -> None:
    op.drop_table("results")
    op.drop_index("ix_image_files_submission_id", table_name="image_files")
    op.drop_table("image_files")
    op.drop_index("ix_submissions_student", table_name="submissions")
    op.drop_index("ix_submissions_queue", table_name="submissions")
    op.drop_index("ix_submissions_assignment", table_name="submissions")
    op.drop_table("submissions")
    op.drop_table("students")
