"""`appl policies list DIR` (the set Pi as a tree of lineage) and `appl policies show FILE` (one file's record)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from appl.cli.common import CliError


def add(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("policies", help="the policy files of a folder as a tree of lineage (list) or one record (show)")
    p.add_argument("action", choices=["list", "show"], help="list: the lineage tree of a folder; show: one record")
    p.add_argument("path", help="list: a folder of policy files (e.g. a cycle's Pi/); show: a policy file or folder")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from appl.policies.history import describe, read_node, render_tree

    path = Path(args.path)
    if not path.exists():
        raise CliError(f"{path} not found; give a folder of policy files or one policy file")
    if args.action == "list":
        if not path.is_dir():
            raise CliError(f"{path} is a file; `appl policies list` takes a folder (use `show` for one file)")
        print(render_tree(path))
        return 0
    files = sorted(path.glob("*.pt")) if path.is_dir() else [path]
    for f in files:
        node = read_node(f)
        print(describe(node))
        print(f"  path {f.resolve()}\n  sha256 {node.sha256}")
        if node.lineage:
            rec = {k: v for k, v in node.lineage.items() if k != "versions"}
            print("  " + json.dumps(rec, indent=2, default=str).replace("\n", "\n  "))
            print(f"  versions {json.dumps(node.lineage.get('versions'))}")
    return 0
