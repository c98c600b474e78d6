# SPDX-License-Identifier: GPL-3.0-or-later
"""A stage of core/ imports only the stages before it (motion → music → model → evaluation → cli).

The imports are read from the source (every ``import``/``from … import`` anywhere in a module, at
its top or inside a function), so a later stage reached for lazily counts too.  The entry points at
core's top (``pipeline``) run the stages in order: motion, music and model do not import them.
"""
import ast
from pathlib import Path

CORE = Path(__file__).resolve().parents[2] / "addon" / "machinedancing" / "core"
STAGES = ("motion", "music", "model", "evaluation", "cli")
#: core's top-level modules that run the stages; only evaluation and cli may call them.
ENTRY_POINTS = ("pipeline",)


def imported_modules(source: str, package: tuple) -> list[tuple]:
    """The core modules ``source`` imports, each as its dotted parts under ``core`` (``package``: the
    parts of the importing module's package under ``core``)."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = list(package[:len(package) - (node.level - 1)])
                if node.module:
                    out.append(tuple(base + node.module.split(".")))
                else:
                    out.extend(tuple(base + [a.name]) for a in node.names)
            elif node.module and node.module.startswith("machinedancing.core."):
                out.append(tuple(node.module.split(".")[2:]))
        elif isinstance(node, ast.Import):
            out.extend(tuple(a.name.split(".")[2:]) for a in node.names
                       if a.name.startswith("machinedancing.core."))
    return out


def violations(stage: str, imports: list[tuple]) -> list[str]:
    """The imports of a module of ``stage`` that reach a later stage or an entry point it may not use."""
    rank = STAGES.index(stage)
    bad = []
    for parts in imports:
        if not parts:
            continue
        if parts[0] in STAGES and STAGES.index(parts[0]) > rank:
            bad.append(".".join(parts))
        elif parts[0] in ENTRY_POINTS and rank < STAGES.index("evaluation"):
            bad.append(".".join(parts))
    return bad


def test_the_check_finds_a_later_stage():
    # model/fitting.py once reached up into evaluation/metrics; the check must see that, lazy or not
    source = "def f():\n    from ..evaluation import metrics\n    from ..music.audio import load_audio\n"
    assert violations("model", imported_modules(source, ("model",))) == ["evaluation"]
    assert violations("music", imported_modules("from .. import pipeline\n", ("music",))) == ["pipeline"]
    assert violations("cli", imported_modules("from ..evaluation import report\n", ("cli",))) == []


def test_no_stage_imports_a_later_one():
    found = []
    for path in sorted(CORE.rglob("*.py")):
        parts = path.relative_to(CORE).with_suffix("").parts
        if parts[0] not in STAGES:
            continue
        package = parts[:-1]
        for target in violations(parts[0], imported_modules(path.read_text(encoding="utf-8"), package)):
            found.append(f"{path.relative_to(CORE)} imports {target}")
    assert not found, "a stage imports a later one:\n" + "\n".join(found)
