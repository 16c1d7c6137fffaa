"""Students of a class: a roster's id and e-mail, active or deactivated, a token that can be revoked.

- `students.external_id` VARCHAR(100) NULL, unique (`uq_students_external_id`): the course's own id (a roster
  CSV's `id` column); NULL for students added by name only, as every student of 0001 is.
- `students.email` VARCHAR(200) NULL.
- `students.active` BOOLEAN NOT NULL DEFAULT true: every existing student stays active; false = deactivated
  (cannot submit; their submissions and results stay).
- `students.token_hash` becomes NULL-able: NULL = the token was revoked (no token matches it; a new one can be
  issued).

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-16
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002"
down_revision: str | Sequence[str] | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("students") as batch_op:
        batch_op.add_column(sa.Column("external_id", sa.String(length=100), nullable=True))
        batch_op.add_column(sa.Column("email", sa.String(length=200), nullable=True))
        batch_op.add_column(sa.Column("active", sa.Boolean(), server_default=sa.true(), nullable=False))
        batch_op.alter_column("token_hash", existing_type=sa.String(length=64), nullable=True)
        batch_op.create_unique_constraint("uq_students_external_id", ["external_id"])


def downgrade() -> None:
    # A revoked token (NULL) cannot be NOT NULL again: give those students an unusable hash first.
    op.execute(sa.text("UPDATE students SET token_hash = 'revoked-' || CAST(id AS VARCHAR(20)) "
                       "WHERE token_hash IS NULL"))
    with op.batch_alter_table("students") as batch_op:
        batch_op.drop_constraint("uq_students_external_id", type_="unique")
        batch_op.alter_column("token_hash", existing_type=sa.String(length=64), nullable=False)
        batch_op.drop_column("active")
        batch_op.drop_column("email")
        batch_op.drop_column("external_id")
