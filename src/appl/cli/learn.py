"""`appl learn METHOD --data DIR [--base POLICY] --out FILE`: learn a parameter policy from recorded interaction
data (the keyboard recorder `appl record`, a ROS bag import, the browser interface), through the learner contract
(appl.learners.base). Everything is checked before any learning starts: the dataset (index, hashes, shapes), the
segment kinds the learner reads, the `--set` overrides of its config, the Theta of --base against the learner's
box, and the world the data names. The policy is written atomically with its lineage (the data's sha256, the
base as parent, the config, seed and versions), then evaluated against its base (default: the Jackal defaults)
on the recorded world when the data names one, and the evaluation is recorded in the lineage.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import inspect
import time
from pathlib import Path

from appl.cli.common import CliError, add_barn_flag


def _learnable() -> list[str]:
    from appl.learners.base import LEARNERS

    return [m for m in LEARNERS if m != "applr"]


def add(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("learn", help="learn a policy from recorded interaction data (appld, appli, apple)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("method", help=f"the learner: {', '.join(_learnable())} (APPLR learns in simulation: appl train)")
    p.add_argument("--data", required=True, metavar="DIR", help="an interaction dataset folder (appl record --out)")
    p.add_argument("--base", metavar="POLICY", help="the policy the data was recorded with or improves (a policy "
                   "file); its parent in the lineage and the baseline of the evaluation (default: Jackal defaults)")
    p.add_argument("--out", required=True, metavar="FILE", help="the policy file to write (.pt)")
    p.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE", default=[],
                   help="override a field of the learner's config, e.g. --set cma.maxiter=10 --set seed=1")
    p.add_argument("--world", metavar="SPEC", help="evaluate on this world (default: the one the data names)")
    p.add_argument("--trials", type=int, default=3, help="evaluation trials per policy (default 3)")
    p.add_argument("--protocol", default="physical-course", help="evaluation protocol (default physical-course)")
    p.add_argument("--no-eval", action="store_true", help="do not evaluate the learned policy")
    p.add_argument("--workers", type=int, default=None, help="evaluation processes (default: all cores)")
    p.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    p.add_argument("--library", metavar="FILE", help="apple: the policy file holding the parameter library the "
                   "feedback was collected with (default: --base, else the named sets the data records)")
    p.add_argument("--continuous", action="store_true", help="apple: learn the continuous policy (seed Eq. 9)")
    add_barn_flag(p)
    p.set_defaults(func=run)


def learner_config(method: str):
    """The default config dataclass of `method` (<METHOD>Config beside its learn function), or None."""
    from appl.learners.base import LEARNERS

    module = importlib.import_module(LEARNERS[method].split(":")[0])
    cls = getattr(module, f"{method.upper()}Config", None)
    return cls() if cls is not None else None


def learner_space(cfg):
    """The parameter box a learner's output declares (its bc_space), or None when the config does not name one."""
    from appl.nav.params import bc_space

    name = getattr(cfg, "bc_space", None)
    return None if name is None else bc_space(name)


def data_world(segments) -> str | None:
    """The world spec the segments were recorded in (meta world_spec, else world), if they agree on one."""
    names = {s.meta.get("world_spec") or s.meta.get("world") for s in segments} - {None}
    return names.pop() if len(names) == 1 else None


def run(args: argparse.Namespace) -> int:
    from appl.config import apply_overrides
    from appl.datasets.interaction import InteractionDataset
    from appl.learners.base import DATA_KINDS, LEARNERS, check_kinds, get_learner
    from appl.policies.files import load_policy
    from appl.policies.lineage import LINEAGE_KEY, data_record, make_lineage, parent_record

    method = args.method.lower()
    if method == "applr":
        raise CliError("APPLR learns in simulation, not from recorded data; use `appl train applr`")
    if method not in LEARNERS:
        raise CliError(f"unknown learner {args.method!r}; `appl learn` knows: {', '.join(_learnable())}")
    out = Path(args.out)
    if out.exists() and not args.force:
        raise CliError(f"{out} exists; give another --out or --force to replace it")
    if args.trials < 1:
        raise CliError(f"--trials {args.trials}: give at least 1 evaluation trial")
    t0 = time.perf_counter()
    print(f"[1/4] reading {args.data}")
    ds = InteractionDataset(args.data)
    segments = ds.segments()
    if method in DATA_KINDS:
        check_kinds(method, segments)
    kinds = sorted({s.kind for s in segments})
    print(f"      {len(segments)} segments ({', '.join(kinds)}), {sum(len(s) for s in segments)} steps")
    extra = []
    if method == "apple":
        extra += [f"library={Path(args.library).resolve()}"] if args.library else []
        extra += ["continuous=true"] if args.continuous else []
    elif args.library or args.continuous:
        raise CliError(f"--library and --continuous are APPLE's; {method} does not take them")
    cfg = apply_overrides(learner_config(method), extra + list(args.set))
    if hasattr(cfg, "check"):
        try:
            cfg.check()
        except ValueError as exc:
            raise CliError(f"{method.upper()} settings: {exc}") from None
    base = None
    if args.base:
        base = load_policy(args.base)
        if hasattr(cfg, "library") and cfg.library is None:  # APPLE: the base's library
            cfg = dataclasses.replace(cfg, library=str(Path(args.base).resolve()))
        box = learner_space(cfg)
        if box is not None and base.space.params != box.params:
            raise CliError(f"--base {args.base} is a policy over Theta {base.space.name!r}, {method.upper()} learns "
                           f"in {box.name!r}; policies of one cycle share one Theta: learn with --set "
                           f"bc_space={base.space.name} or give a base over {box.name!r}")
    world = args.world or data_world(segments)
    if not args.no_eval:
        if world is None:
            print("      the data names no single world: the learned policy will not be evaluated (give --world)")
        else:
            from appl.world.registry import resolve_worlds
            from appl.world.world import WorldError

            try:
                if len(resolve_worlds(world, barn_root=args.barn)) != 1:
                    raise CliError(f"--world {world!r} names several worlds; give one")
            except WorldError as exc:
                if args.world:
                    raise
                print(f"      the data's world {world!r} cannot be rebuilt ({exc}); the policy will not be evaluated")
                world = None
    print(f"[2/4] learning {method.upper()}")
    learn = get_learner(method)
    kwargs = {"log": lambda m: print(f"      {m}", flush=True)}
    if base is not None and "base" in inspect.signature(learn).parameters:
        kwargs["base"] = base
    policy = learn(segments, cfg, **kwargs)
    lineage = (policy.meta or {}).get(LINEAGE_KEY) or make_lineage(method, [data_record(segments)], config=cfg,
                                                                   seed=getattr(cfg, "seed", None))
    for d in lineage.get("data", []):
        if isinstance(d, dict) and d.get("path") is None:
            d["path"] = str(Path(args.data).resolve())
    if args.base:
        parents = [p for p in lineage.get("parents", []) if p.get("sha256") != parent_record(args.base)["sha256"]]
        lineage["parents"] = [parent_record(args.base)] + parents
    policy.meta = {**(policy.meta or {}), LINEAGE_KEY: lineage}
    print(f"[3/4] writing {out}")
    policy.save(out)
    if args.no_eval or world is None:
        print(f"wrote {out} ({time.perf_counter() - t0:.0f} s); not evaluated")
        return 0
    from appl.eval.against_base import evaluate_against_base, record_evaluation

    print(f"[4/4] evaluating against {'--base' if args.base else 'the Jackal defaults'} on {world}, "
          f"{args.trials} trials ({args.protocol})")
    ev = evaluate_against_base(out, world, out.with_name(out.stem + ".eval"), base_path=args.base,
                               trials=args.trials, protocol=args.protocol, workers=args.workers,
                               barn_root=args.barn)
    record_evaluation(out, ev)
    p = "" if ev["p_value"] is None else f", Welch p = {ev['p_value']:.3g}"
    print(f"      learned {ev['mean_time']:.1f} s ({ev['success']}/{args.trials} success) vs base "
          f"{ev['baseline_mean_time']:.1f} s ({ev['baseline_success']}/{args.trials}){p}")
    print(f"wrote {out} with its evaluation ({time.perf_counter() - t0:.0f} s)")
    return 0
