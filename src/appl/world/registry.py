"""Turn a world spec string into worlds.

Accepted specs:
    barn:12               one BARN world (index 0..299)
    barn:train            the 250 APPLR training worlds; barn:test the 50 test worlds; barn:all all 300
    barn:0-9              an inclusive range; barn:1,5,7 or barn:1,10-12 a list of indices and ranges
    barn:test@applr       any barn spec + @applr uses the APPLR start/goal (@challenge, the default: BARN Challenge)
    gen:0-9               generated BARN-like worlds with seeds 0..9 (an inclusive range, like barn:0-9;
                          gen:0-9,20-29 a list of ranges); world gen:N is the one with seed N
    gen:seed=5            one generated world with seed 5
    gen:100-109,fill=0.25,passes=2
                          comma-separated: seed ranges, then key=value options fill (0.2), passes (3),
                          seed (one world), count and seed0 (count worlds from seed seed0); @applr works too
    gen:10                the older form: 10 worlds with seeds 0..9 (still read, with a warning naming
                          gen:0-9, because barn:10 is one world)
    course:appld          a named course (appld, appli-train, appli-unseen, all); course:appld,seed=3
    course:open+corridor+curve:left
                          a custom course from region kinds joined by '+'
    path/to/world.yaml    an appl world file (.yaml, .yml or .json)
    path/to/map.yaml      a ROS map_server map (a YAML with an `image:` key; needs appl_start/appl_goal keys)
"""

from __future__ import annotations

import warnings
from pathlib import Path

import yaml

from appl.world.barn import BARN_TEST_IDS, BARN_TRAIN_IDS, N_WORLDS, find_barn_root, load_barn_world
from appl.world.courses import COURSES, load_course, make_course
from appl.world.fileformat import SUFFIXES, load_world_file
from appl.world.generator import generate_world
from appl.world.mapfile import load_ros_map
from appl.world.world import World, WorldError

FORMS = ("barn:N", "barn:train", "barn:test", "barn:all", "barn:A-B", "barn:A-B/STEP", "barn:N,M,...", "barn:...@applr",
         "gen:A-B", "gen:seed=S", "gen:A-B,fill=F,passes=P", "gen:count=N,seed0=S", "course:NAME",
         "course:KIND+KIND+...",
         "a world file (.yaml/.yml/.json)", "a ROS map YAML (with an image: key)")


def list_world_sources() -> str:
    """Help text describing every accepted world spec."""
    return (
        "World specs:\n"
        "  barn:12 | barn:train (250) | barn:test (50) | barn:all (300) | barn:0-9 | barn:0-297/3 | barn:1,5,7\n"
        "      BARN worlds (needs --barn DIR or APPL_BARN_DIR); add @applr for the APPLR start/goal\n"
        "  gen:0-9 | gen:seed=5 | gen:100-109,fill=0.25,passes=2 | gen:count=10,seed0=100\n"
        "      generated BARN-like worlds by seed (world gen:N has seed N; fill in (0, 0.6), passes 0..10);\n"
        "      @applr works too\n"
        f"  course:NAME[,seed=S]  hand-built courses: {', '.join(COURSES)}\n"
        "  course:open+corridor+gap+curve+uturn+field  a custom course (curve:left, uturn:right ... fix a turn)\n"
        "  FILE.yaml | FILE.yml | FILE.json  an appl world file\n"
        "  MAP.yaml  a ROS map_server map (image: key) with appl_start: [x, y, yaw] and appl_goal: [x, y]"
    )


def _unknown(spec: str, why: str = "") -> WorldError:
    reason = f" ({why})" if why else ""
    prefix = spec.partition(":")[0].strip().lower() + ":"
    # A known prefix with a bad body only needs that prefix's forms.
    forms = [f for f in FORMS if f.startswith(prefix)] or list(FORMS)
    return WorldError(f"unknown world spec {spec!r}{reason}; accepted forms: {', '.join(forms)}")


def _int(text: str, spec: str, what: str) -> int:
    try:
        return int(text.strip())
    except ValueError:
        raise _unknown(spec, f"{what} must be an integer, got {text.strip()!r}") from None


def _split_mode(body: str, spec: str) -> tuple[str, str]:
    body, _, mode = body.partition("@")
    mode = mode.strip().lower() or "challenge"
    if mode not in ("challenge", "applr"):
        raise _unknown(spec, f"start/goal mode must be @challenge or @applr, got @{mode}")
    return body.strip(), mode


def _barn_ids(sel: str, spec: str) -> list[int]:
    named = {"train": BARN_TRAIN_IDS, "test": BARN_TEST_IDS, "all": tuple(range(N_WORLDS))}
    if sel.lower() in named:
        return list(named[sel.lower()])
    ids: list[int] = []
    for part in sel.split(","):
        rng, slash, step_text = part.partition("/")
        lo, dash, hi = rng.partition("-")
        if slash and not dash:
            raise _unknown(spec, f"a step (/{step_text.strip()}) needs a range, e.g. 0-297/3")
        if dash:
            a, b = _int(lo, spec, "a range start"), _int(hi, spec, "a range end")
            step = _int(step_text, spec, "a range step") if slash else 1
            if a > b:
                raise _unknown(spec, f"range {a}-{b} is empty")
            if step < 1:
                raise _unknown(spec, f"a range step must be >= 1, got {step}")
            ids.extend(range(a, b + 1, step))
        else:
            ids.append(_int(part, spec, "a BARN index"))
    bad = [i for i in ids if not 0 <= i < N_WORLDS]
    if bad:
        raise WorldError(f"world spec {spec!r}: BARN indices must be in 0..{N_WORLDS - 1} (got {bad[0]})")
    return ids


class GenSpecWarning(FutureWarning):
    """A gen: spec in the older count form (gen:10 = seeds 0..9), which reads unlike barn:10 (one world)."""


def _gen(body: str, spec: str) -> list[World]:
    body, mode = _split_mode(body, spec)
    count, seed0, seed = None, None, None
    legacy = False
    ranges: list[int] = []
    fill, passes = 0.2, 3
    for part in (p.strip() for p in body.split(",") if p.strip()):
        key, eq, value = part.partition("=")
        key = key.strip().lower()
        if not eq:
            lo, dash, hi = key.partition("-")
            if dash:
                a, b = _int(lo, spec, "a seed range start"), _int(hi, spec, "a seed range end")
                if a > b:
                    raise _unknown(spec, f"range {a}-{b} is empty")
                ranges.extend(range(a, b + 1))
                continue
            if count is not None:
                raise _unknown(spec, "give the count once (or seed ranges, e.g. gen:0-4,10-14)")
            count = _int(key, spec, "the count")
            legacy = True
        elif key == "seed":
            seed = _int(value, spec, "seed")
        elif key == "seed0":
            seed0 = _int(value, spec, "seed0")
        elif key == "count":
            count = _int(value, spec, "count")
        elif key == "passes":
            passes = _int(value, spec, "passes")
        elif key == "fill":
            try:
                fill = float(value)
            except ValueError:
                raise _unknown(spec, f"fill must be a number, got {value!r}") from None
        else:
            raise _unknown(spec, f"unknown gen option {key!r}; options: seed, count, seed0, fill, passes")
    if legacy and seed is None and count >= 1:
        first = seed0 or 0
        opts = (f",fill={fill:g}" if fill != 0.2 else "") + (f",passes={passes}" if passes != 3 else "")
        new = f"gen:{first}-{first + count - 1}{opts}" + ("@applr" if mode == "applr" else "")
        warnings.warn(f"{spec!r}: a bare number in gen: is a count ({count} worlds, seeds {first}.."
                      f"{first + count - 1}), unlike barn:{count} (one world); write {new}", GenSpecWarning,
                      stacklevel=3)
    if ranges:
        if seed is not None or count is not None or seed0 is not None:
            raise _unknown(spec, "seed ranges already name the seeds; drop seed=, count= and seed0=")
        seeds = ranges
    elif seed is not None:
        if count not in (None, 1) or seed0 is not None:
            raise _unknown(spec, "seed= makes one world; use a seed range (gen:100-109) for several")
        seeds = [seed]
    else:
        if count is not None and count < 1:
            raise _unknown(spec, "the count must be >= 1")
        first = seed0 or 0
        seeds = list(range(first, first + (count or 1)))
    return [generate_world(s, fill=fill, passes=passes, start_goal=mode) for s in seeds]


def world_spec(world: World) -> str:
    """A spec that gives back exactly `world` (for messages that suggest one world)."""
    meta = world.meta or {}
    mode = "@applr" if meta.get("start_goal") == "applr" else ""
    if meta.get("source") == "generator":
        opts = "".join([f",fill={meta['fill']:g}" if meta.get("fill", 0.2) != 0.2 else "",
                        f",passes={meta['passes']}" if meta.get("passes", 3) != 3 else ""])
        return f"gen:seed={meta['seed']}{opts}{mode}"
    if meta.get("source") == "barn":
        return f"barn:{meta['index']}{mode}"
    return world.name


def _course(body: str, spec: str) -> list[World]:
    name, *opts = [p.strip() for p in body.split(",")]
    seed = 0
    for opt in opts:
        key, eq, value = opt.partition("=")
        if key.strip().lower() != "seed" or not eq:
            raise _unknown(spec, f"course option {opt!r}; the only option is seed=S")
        seed = _int(value, spec, "seed")
    if "+" in name:
        return [make_course(name.split("+"), seed=seed, name=f"course:{name}")]
    if name not in COURSES:
        raise WorldError(f"unknown course {name!r} in {spec!r}; known courses: {', '.join(COURSES)} "
                         "(or join region kinds with '+', e.g. course:open+corridor+curve)")
    return [load_course(name, seed=seed)]


def _file(path: Path) -> list[World]:
    if path.suffix.lower() in (".yaml", ".yml"):
        try:
            doc = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError):
            doc = None  # load_world_file reports the read or syntax error with its line
        if isinstance(doc, dict) and "image" in doc and "format" not in doc:
            return [load_ros_map(path)]
    return [load_world_file(path)]


def resolve_worlds(spec: str, barn_root: str | Path | None = None) -> list[World]:
    """The worlds named by `spec` (see the module docstring or list_world_sources())."""
    spec = str(spec).strip()
    path = Path(spec)
    if path.suffix.lower() in SUFFIXES:
        if not path.is_file():
            raise WorldError(f"world file {spec!r} not found")
        return _file(path)
    prefix, colon, body = spec.partition(":")
    prefix = prefix.strip().lower()
    if not colon or not body.strip():
        raise _unknown(spec)
    if prefix == "barn":
        sel, mode = _split_mode(body, spec)
        ids = _barn_ids(sel, spec)
        root = find_barn_root(barn_root)
        return [load_barn_world(i, root, mode) for i in ids]
    if prefix == "gen":
        return _gen(body, spec)
    if prefix == "course":
        return _course(body, spec)
    raise _unknown(spec)
