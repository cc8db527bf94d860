"""The set Pi of the cycle of learning as a tree of lineage: every policy file of a folder, linked to its parents by
sha256 (appl.policies.lineage). Files written before policies carried a lineage are roots marked "(no lineage)";
a parent that is not in the folder is shown by name and sha256 under the file that names it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from appl.policies.files import read_blob
from appl.policies.lineage import LINEAGE_KEY, file_sha256


@dataclass
class PolicyNode:
    path: Path
    sha256: str
    kind: str | None
    lineage: dict | None
    error: str | None = None
    children: list[PolicyNode] = field(default_factory=list)

    @property
    def name(self) -> str:
        return self.path.stem

    def parents(self) -> list[dict]:
        return list((self.lineage or {}).get("parents") or [])


def read_node(path: str | Path) -> PolicyNode:
    path = Path(path)
    sha = file_sha256(path)
    try:
        blob = read_blob(path)
    except ValueError as exc:
        return PolicyNode(path, sha, None, None, error=str(exc))
    return PolicyNode(path, sha, blob.get("kind"), (blob.get("meta") or {}).get(LINEAGE_KEY))


def policy_tree(folder: str | Path, pattern: str = "*.pt") -> tuple[list[PolicyNode], list[PolicyNode]]:
    """(roots, all nodes) of the policy files in `folder`; a node hangs under each of its parents found there."""
    nodes = [read_node(p) for p in sorted(Path(folder).glob(pattern)) if p.is_file()]
    by_sha = {n.sha256: n for n in nodes}
    roots = []
    for n in nodes:
        found = [by_sha[p["sha256"]] for p in n.parents() if p.get("sha256") in by_sha]
        for parent in found:
            parent.children.append(n)
        if not found:
            roots.append(n)
    return roots, nodes


def describe(node: PolicyNode) -> str:
    """One line: learner, data, seed and evaluation of a policy file."""
    if node.error:
        return f"{node.name}  (unreadable: {node.error})"
    lin = node.lineage
    if not lin:
        return f"{node.name}  [{node.kind}] (no lineage)  sha {node.sha256[:10]}"
    data = []
    for d in lin.get("data") or []:
        if "sha256" in d:
            data.append(f"{d.get('kind')} {str(d.get('sha256'))[:10]} ({d.get('segments')} seg)")
        else:
            worlds = d.get("worlds", "")
            worlds = ",".join(map(str, worlds)) if isinstance(worlds, (list, tuple)) else str(worlds)
            data.append(f"{d.get('kind')} {worlds}".strip())
    parts = [f"{node.name}  [{lin.get('learner')}]", f"sha {node.sha256[:10]}"]
    if data:
        parts.append("data " + "; ".join(data))
    parts.append(f"seed {lin.get('seed')}")
    ev = lin.get("evaluation")
    parts.append("evaluation " + (summarize_evaluation(ev) if ev else "none"))
    return "  ".join(parts)


def summarize_evaluation(ev: dict[str, Any]) -> str:
    try:
        p = "" if ev.get("p_value") is None else f", p {ev['p_value']:.2g}"
        base = Path(str(ev.get("baseline"))).stem
        return (f"{ev['mean_time']:.1f} s vs {base} {ev['baseline_mean_time']:.1f} s on {ev.get('worlds')} "
                f"({ev.get('trials')} trials{p})")
    except (KeyError, TypeError, ValueError):
        return str(ev)


def render_tree(folder: str | Path) -> str:
    """The tree of `folder` as text (each node once per parent it has in the folder)."""
    roots, nodes = policy_tree(folder)
    if not nodes:
        return f"{folder}: no policy files (*.pt)"
    by_sha = {n.sha256 for n in nodes}
    lines = [f"{folder}: {len(nodes)} policies"]

    def walk(n: PolicyNode, prefix: str, last: bool, depth: int, seen: tuple[str, ...]) -> None:
        branch = "" if depth == 0 else ("`-- " if last else "|-- ")
        lines.append(prefix + branch + describe(n))
        child_prefix = prefix + ("" if depth == 0 else ("    " if last else "|   "))
        for p in n.parents():
            if p.get("sha256") not in by_sha:
                lines.append(child_prefix + f"    (parent {p.get('name')} sha {str(p.get('sha256'))[:10]} not in "
                             "this folder)")
        if n.sha256 in seen:  # a cycle in the records: stop
            return
        for i, c in enumerate(n.children):
            walk(c, child_prefix, i == len(n.children) - 1, depth + 1, seen + (n.sha256,))

    for r in roots:
        walk(r, "", True, 0, ())
    return "\n".join(lines)
