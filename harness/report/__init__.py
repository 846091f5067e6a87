"""``apogen report``: the dissertation's tables and figures reproduced from the generated C."""
from __future__ import annotations


def generated(args) -> str | None:
    """The generated folder a report reads: ``args.resolve_gen()`` when the command line gives one
    (it finds --gen, the project's output folder or the default generation, which may have to be
    made: after the outputs are checked), else ``args.gen``."""
    resolve = getattr(args, "resolve_gen", None)
    return resolve() if resolve is not None else getattr(args, "gen", None)
