"""The package layering, read from the source (no imports run): geometry <- synth <- flex
<- eval, no import cycle among the project's modules (imports inside functions included:
a deferred import hides a cycle, it does not remove it), ``bpy`` only in synth/blender/,
every import of a project module inside a function says why it is deferred (a comment
on its line, or in the comment lines or the ``try:`` line right above it), and the
inference package flex/people/ reads no ground truth."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("geometry", "synth", "flex", "eval")  # each may import only the ones before it
#: the ground-truth-free package: videos or detections -> people in 3D (flex.video, eval.pipeline)
INFERENCE = "flex.people"
#: what reads or scores against ground truth, by name: the identity scoring and oracles
#: (eval.identity), the sim's exact-2D detector, the sequence reader (gt.npz)
GROUND_TRUTH_NAMES = {"shuffle_people", "identity_metrics", "switch_frames", "association_accuracy", "track_truth",
                      "score_over_time", "read_sequence", "SequenceData", "detect_sequence",
                      "run_sequence", "hide_identities", "true_identity_detections"}


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in LAYERS:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            parts = f.relative_to(ROOT).with_suffix("").parts
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    return out


MODULES = _modules()


def _targets(mod: str, node) -> list[str]:
    """Project modules an import statement names (a `from pkg import name` that is a module
    counts as that module)."""
    if isinstance(node, ast.Import):
        names = [a.name for a in node.names]
    else:
        if node.level:
            base = mod.split(".") if MODULES[mod].name == "__init__.py" else mod.split(".")[:-1]
            base = base[:len(base) - node.level + 1]
            src = ".".join(base + ([node.module] if node.module else []))
        else:
            src = node.module or ""
        names = [src] + [f"{src}.{a.name}" for a in node.names if f"{src}.{a.name}" in MODULES]
    out = []
    for n in names:
        while n and n not in MODULES and "." in n:
            n = n.rsplit(".", 1)[0]
        if n in MODULES and n != mod:
            out.append(n)
    return out


def _reason(lines: list[str], lineno: int) -> str:
    """The comment that explains the import at 1-based ``lineno``: on its line, else the
    comment lines directly above it (through a ``try:`` and the other imports of the same
    block)."""
    at = lines[lineno - 1]
    if "#" in at:
        return at.split("#", 1)[1].strip()
    out, i = [], lineno - 2
    while i >= 0 and lines[i].strip().startswith(("#", "try:", "from ", "import ")):
        if lines[i].strip().startswith(("#", "try:")) and "#" in lines[i]:
            out.append(lines[i].split("#", 1)[1].strip())
        i -= 1
    return " ".join(reversed(out))


def _imports():
    """(module, target, lineno, at_top_level, reason) for every project import."""
    rows = []
    for mod, f in MODULES.items():
        text = f.read_text()
        lines = text.splitlines()
        tree = ast.parse(text)
        top = set()  # module level, including the bodies of module-level `if` / `try` blocks
        for stmt in tree.body:
            top.add(id(stmt))
            if isinstance(stmt, (ast.If, ast.Try)):
                top |= {id(s) for s in stmt.body}
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                for t in _targets(mod, node):
                    rows.append((mod, t, node.lineno, id(node) in top, _reason(lines, node.lineno)))
    return rows


IMPORTS = _imports()


def test_the_source_tree_is_read():
    """The checks below would pass vacuously on an empty tree: at least the four packages'
    main modules and a few hundred project imports are seen."""
    for m in ("geometry.camera", "synth.render", "flex.api", "eval.run", "synth.blender.studio"):
        assert m in MODULES
    assert len(IMPORTS) > 200


def test_layers_only_import_downwards():
    bad = [(m, t, ln) for m, t, ln, _, _ in IMPORTS if LAYERS.index(t.split(".")[0]) > LAYERS.index(m.split(".")[0])]
    assert bad == [], f"imports against the layering {' <- '.join(LAYERS)}: {bad}"


def test_no_import_cycles():
    graph: dict[str, set[str]] = {m: set() for m in MODULES}
    for m, t, *_ in IMPORTS:
        graph[m].add(t)
    cycles, state = [], {}

    def visit(m, path):
        state[m] = "open"
        for t in sorted(graph[m]):
            if state.get(t) == "open":
                cycles.append(path[path.index(t):] + [t])
            elif t not in state:
                visit(t, path + [t])
        state[m] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    assert cycles == [], f"import cycles (function-level imports included): {cycles}"


def test_bpy_only_in_synth_blender():
    bad = []
    for mod, f in MODULES.items():
        if mod.startswith("synth.blender"):
            continue
        for node in ast.walk(ast.parse(f.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            bad += [(mod, node.lineno) for n in names if n.split(".")[0] in ("bpy", "bmesh", "mathutils")]
    assert bad == [], f"bpy imported outside synth/blender/: {bad}"


def test_deferred_project_imports_say_why():
    """An import of a project module inside a function hides the dependency graph; it is
    allowed only with a reason beside it (e.g. the module pulls in bpy, mediapipe or torch,
    or a measured start-up cost)."""
    bad = sorted({f"{MODULES[m].relative_to(ROOT)}:{ln}" for m, _, ln, top, why in IMPORTS if not top and len(why) < 10})
    assert bad == [], "function-level imports of project modules without a reason comment: " + ", ".join(bad)


def _ground_truth_reads(text: str) -> list[str]:
    """Where a module's source reads ground truth: the string ``gt.npz``, an import of eval,
    an ``.gt`` attribute (``d.gt[...]``), or a name of :data:`GROUND_TRUTH_NAMES` or
    starting with ``oracle_`` (called, imported or referenced)."""
    out = [f"line {i}: 'gt.npz'" for i, line in enumerate(text.splitlines(), 1) if "gt.npz" in line]
    for node in ast.walk(ast.parse(text)):
        names = []
        if isinstance(node, ast.Import):
            out += [f"line {node.lineno}: import {a.name}" for a in node.names if a.name.split(".")[0] == "eval"]
            names = [a.asname or a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if (node.module or "").split(".")[0] == "eval" and not node.level:
                out.append(f"line {node.lineno}: from {node.module} import")
            names = [a.name for a in node.names]
        elif isinstance(node, ast.Attribute):
            if node.attr == "gt":
                out.append(f"line {node.lineno}: .gt")
            names = [node.attr]
        elif isinstance(node, ast.Name):
            names = [node.id]
        elif isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            names = [node.name]
        out += [f"line {node.lineno}: {n}" for n in names if n in GROUND_TRUTH_NAMES or n.startswith(("oracle_", "_oracle"))]
    return out


def test_inference_reads_no_ground_truth():
    """flex/people/ (what flex.video runs on your videos and eval.pipeline on rendered
    sequences) never reads ground truth: no gt.npz, no eval import, no ``.gt`` access, no
    identity scoring or oracle; the evaluator passes it the number of people."""
    files = {m: f for m, f in MODULES.items() if m == INFERENCE or m.startswith(INFERENCE + ".")}
    assert len(files) >= 7, sorted(files)  # the package and its modules are seen
    bad = {m: hits for m, f in files.items() if (hits := _ground_truth_reads(f.read_text()))}
    assert bad == {}, f"{INFERENCE} reads ground truth: {bad}"


@pytest.mark.parametrize("snippet", [
    'import numpy as np\nz = np.load(seq / "gt.npz")',
    "from eval.identity import track_truth",
    "import eval.pipeline",
    "def f(d):\n    return d.gt['joints2d']",
    "def f(d):\n    return d.gt",
    "from geometry import x\nx.oracle_over_time(truth, 2)",
    "from synth.io import read_sequence",
    "def f(a, b):\n    return M.identity_metrics(a, b)",
])
def test_the_ground_truth_check_sees_each_kind_of_read(snippet):
    assert _ground_truth_reads(snippet), snippet


def test_the_ground_truth_check_passes_clean_code():
    clean = '''"""Crops around the previous detection (the evaluator adds oracle boxes)."""
import numpy as np
from geometry.detections import detected_person


def f(kp, n_people):
    return detected_person(kp).any(), n_people
'''
    assert _ground_truth_reads(clean) == []
