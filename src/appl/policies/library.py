"""Parameter-library policies (seed Sec. 3.4): theta = M(B_phi(s)), a context predictor and one parameter set
per context. APPLD: an MLP classifier + the mode filter (Eq. 4). APPLI: an EDL classifier, the confidence rule
(Eq. 6: context 0 = the default parameters when unsure) + the mode filter.

File format (torch.save dict, atomic): format "appl-policy", version 1, kind "library", variant "appld" or
"appli", the Theta declaration, the library (context -> theta, context 0 = default for APPLI), the classifier
(architecture name: "mlp", "mlp-std" = the MLP behind a fitted per-beam standardisation, or "conv";
input size, number of contexts, state_dict), epsilon_u, the mode-filter window p, and
path_check (APPLI's path-bearing validity test; absent in older files = off).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from appl.nav.params import ParamSpace
from appl.policies.base import MetaObservation
from appl.policies.context import (
    APPLI_BEAMS,
    ConvScanNet,
    ModeFilter,
    Standardize,
    appld_features,
    appld_mlp,
    appli_features,
    confident_context,
    path_bearing_ok,
)
from appl.policies.files import FORMAT, VERSION, check_space, read_blob, save_blob, space_to_dict


class ParameterLibraryPolicy:
    def __init__(self, variant: str, library: dict[int, np.ndarray], net: torch.nn.Module, space: ParamSpace,
                 window: int = 3, epsilon_u: float = 0.8, meta: dict | None = None, name: str | None = None,
                 path_check: bool = False):
        if variant not in ("appld", "appli"):
            raise ValueError(f"variant must be 'appld' or 'appli', got {variant!r}")
        self.variant = variant
        self.space = space
        self.library = {int(k): space.validate(v, "raise") for k, v in library.items()}
        if variant == "appli":
            self.library.setdefault(0, space.default.copy())
        self.net = net.eval()
        self.window = window
        self.epsilon_u = epsilon_u
        self.path_check = bool(path_check) and variant == "appli"  # APPLI: unsure when the path turns away
        self.filter = ModeFilter(window)
        self.meta = meta or {}
        self.name = name or variant
        self.contexts: list[int] = []  # the contexts chosen during the current episode
        self.last_arm = -1  # the index of the last context in `library_list` (APPLE's arm)

    @property
    def library_list(self) -> list[np.ndarray]:
        """The parameter sets in context order (APPLE's arms; the order learners.apple.load_library reads)."""
        return [self.library[c] for c in sorted(self.library)]

    @property
    def set_names(self) -> list[str]:
        return ["default" if c == 0 and self.variant == "appli" else f"context{c}" for c in sorted(self.library)]

    def reset(self) -> None:
        self.filter.reset()
        self.contexts = []
        self.last_arm = -1

    def features(self, scan: np.ndarray) -> np.ndarray:
        return appld_features(scan) if self.variant == "appld" else appli_features(scan)

    def predict(self, scan: np.ndarray) -> int:
        x = torch.as_tensor(self.features(scan)[None])
        with torch.no_grad():
            logits = self.net(x)
        if self.variant == "appld":
            return int(logits.argmax(dim=1).item()) + 1  # APPLD contexts are numbered 1..K
        return int(confident_context(logits, self.epsilon_u, offset=1)[0])

    def __call__(self, obs: MetaObservation) -> np.ndarray:
        c = self.predict(obs.scan)
        if self.path_check and not path_bearing_ok(obs.plan_ahead):
            c = 0
        c = self.filter(c)
        self.contexts.append(c)
        if c not in self.library:
            self.last_arm = -1
            return self.space.default.copy()
        self.last_arm = sorted(self.library).index(c)
        return self.library[c].copy()

    # ---------------------------------------------------------------------------------------------- files
    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arch = "conv" if self.variant == "appli" else "mlp-std" if isinstance(self.net[0], Standardize) else "mlp"
        first = next(iter(self.net.parameters()))
        n_in = APPLI_BEAMS if arch == "conv" else first.shape[1]
        k = list(self.net.parameters())[-1].shape[0]
        blob = {"format": FORMAT, "version": VERSION, "kind": "library", "variant": self.variant,
                "space": space_to_dict(self.space), "library": {str(c): th.tolist() for c, th in self.library.items()},
                "classifier": {"arch": arch, "n_in": int(n_in), "k": int(k), "state_dict": self.net.state_dict()},
                "epsilon_u": self.epsilon_u, "window": self.window, "path_check": self.path_check, "meta": self.meta}
        return save_blob(blob, path)

    @classmethod
    def load(cls, path: str | Path, space: ParamSpace | None = None) -> ParameterLibraryPolicy:
        blob = read_blob(path, "library")
        file_space = check_space(path, blob, space)
        c = blob["classifier"]
        if c["arch"] in ("mlp", "mlp-std"):
            net = appld_mlp(c["n_in"], c["k"], standardize=c["arch"] == "mlp-std")
        else:
            net = ConvScanNet(c["n_in"], c["k"])
        net.load_state_dict(c["state_dict"])
        lib = {int(k): np.array(v) for k, v in blob["library"].items()}
        return cls(blob["variant"], lib, net, file_space, blob["window"], blob["epsilon_u"], blob.get("meta"),
                   name=Path(path).stem, path_check=blob.get("path_check", False))

