"""Training entry point: ``python train.py task=<name> [key=value ...]``.

The task name is looked up in the task registry (wbpose.tasks); an unknown one exits 2
listing the registered tasks.
"""

from __future__ import annotations

from wbpose.cli import CliError, parse_overrides


def main(argv: list[str]) -> int:
    from wbpose import tasks

    overrides = parse_overrides(argv)
    name = overrides.pop("task", None)
    if name is None:
        raise CliError(f"task= is required (registered tasks: {', '.join(tasks.names()) or 'none yet'})")
    try:
        tasks.get(str(name))
    except KeyError as exc:
        raise CliError(exc.args[0]) from None
    raise CliError(f"task {name!r} is registered but training is not wired yet")
