"""What a batch did: its records, and the lines ``holo2d batch`` prints of them.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass
class BatchResult:
    """What :func:`run_batch` did: the records of this run's inputs, by output path."""

    records: dict
    manifest: Path
    dashboard: str | None = None

    def count(self, status: str) -> int:
        return sum(r["status"] == status for r in self.records.values())

    @property
    def failed(self) -> list:
        return [r for r in self.records.values() if r["status"] == "error"]


def report(res: BatchResult, out, seconds: float, echo) -> None:
    """Print the outputs written, each failure and a summary line.

    ``echo(text, err=False)`` prints one line (:func:`click.echo`): the paths
    written to stdout, the failures and the summary to stderr.
    """
    for rec in sorted(res.records.values(), key=lambda r: r["output"]):
        if rec["status"] == "done":
            for path in rec["outputs"]:
                echo(str(Path(out) / path))
    for rec in res.failed:
        echo(f"holo2d: error: {rec['input']}: {rec['error']}", err=True)
    echo(f"holo2d: {res.count('done')} done, {res.count('skipped')} skipped, "
         f"{len(res.failed)} failed of {len(res.records)} input(s) in "
         f"{seconds:.1f} s; manifest {res.manifest}", err=True)
