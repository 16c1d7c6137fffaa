"""`grader batch`'s terminal output (rich): the progress bar while grading and the summary table after."""

from __future__ import annotations

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    ProgressColumn,
    Task,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.progress import Progress as RichBar
from rich.table import Table
from rich.text import Text

from grader.classroom.batch import BatchReport
from grader.grading.result import FINAL_STATUSES


class _Rate(ProgressColumn):
    """Students per minute."""

    def render(self, task: Task) -> Text:
        speed = task.finished_speed or task.speed or (
            task.completed / task.elapsed if task.completed and task.elapsed else None)
        if not speed:
            return Text("-- /min", style="progress.data.speed")
        return Text(f"{speed * 60:.1f} /min", style="progress.data.speed")


class RichProgress:
    """A rich progress bar: done / total, counts per status, rate and ETA (on `console`, e.g. stderr)."""

    def __init__(self, console: Console) -> None:
        self.console = console
        self._progress: RichBar | None = None
        self._task: TaskID | None = None
        self._counts: dict[str, int] = {}
        self._skipped = 0

    def start(self, total: int, skipped: int) -> None:
        self._skipped = skipped
        self._progress = RichBar(TextColumn("[bold]grading[/]"), BarColumn(bar_width=24), MofNCompleteColumn(),
                                 _Rate(), TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
                                 TextColumn("{task.description}"), console=self.console, transient=False)
        self._progress.start()
        self._task = self._progress.add_task(self._description(), total=total)

    _SHORT = {"graded": "ok", "compile_error": "compile", "timeout": "timeout", "crashed": "crash",
              "invalid": "invalid"}

    def _description(self) -> str:
        parts = [f"{n} {self._SHORT.get(status, status)}" for status, n in sorted(self._counts.items())]
        if self._skipped:
            parts.append(f"{self._skipped} unchanged")
        return ", ".join(parts)

    def advance(self, student: str, result: dict) -> None:
        self._counts[result["status"]] = self._counts.get(result["status"], 0) + 1
        assert self._progress is not None and self._task is not None, "advance() before start()"
        self._progress.update(self._task, advance=1, description=self._description())

    def stop(self) -> None:
        if self._progress is not None:
            self._progress.stop()


def print_summary(r: BatchReport, console: Console) -> None:
    """The final table: students per status with their mean score, then where the outputs are."""
    table = Table("status", "students", "mean score", title=f"{r.assignment.name} ({r.profile})")
    by_status: dict[str, list[float]] = {}
    for _, data in r.results:
        by_status.setdefault(data["status"], []).append(float(data["score"]))
    for status in FINAL_STATUSES:
        if status in by_status:
            scores = by_status[status]
            table.add_row(status, str(len(scores)), f"{sum(scores) / len(scores):.2f}")
    sc = r.insights.get("score", {})
    table.add_section()
    table.add_row("all", str(len(r.results)), f"{sc['mean']:.2f}" if sc.get("mean") is not None else "-")
    console.print(table)
    console.print(f"graded {len(r.graded)}, unchanged {len(r.skipped)} (skipped) in {r.duration_s:.1f} s",
                  highlight=False)
    mistakes = r.insights.get("mistakes", [])
    if mistakes:
        console.print("most frequent mistakes: " + ", ".join(f"{m['mistake_id']} ({m['count']})"
                                                              for m in mistakes[:5]), highlight=False)
    copies = [c for c in r.insights.get("identical_sources", [])]
    if copies:
        console.print(f"identical sources: {len(copies)} group(s), e.g. " + ", ".join(copies[0]["students"]),
                      highlight=False)
    console.print(f"report: {r.out / 'report.html'}  summary: {r.out / 'summary.csv'}  "
                  f"junit: {r.out / 'junit.xml'}", highlight=False)
