"""The generated guidance step functions as "law" objects for the closed loop (through cffi).

A law has ``init(**params) -> status``, ``step(dt, x, xd, xf, xfd, obs, obs_v, P) ->
(status, dv, tau)`` and ``state`` (a read-only mapping of the C struct). The NumPy truth model
(:class:`apogen.harness.check.guidance_ref.NumpyLaw`) has the same interface, so the closed loop, the
validation and the campaigns run either.
"""
from __future__ import annotations

from collections.abc import Mapping
from functools import lru_cache

import numpy as np

from apogen.harness.build.library import Library, generated_dir

MODELS = ("cwh", "saa")
#: the dissertation's laws and their firing-margin variants (a variant's init is its law's)
METHODS = ("apf", "aapf", "apf_margin", "aapf_margin")


@lru_cache(maxsize=None)
def library(gen_dir: str | None = None) -> Library:
    """One built library per process (workers of a campaign load it once); None: the default
    generation."""
    return Library(generated_dir(gen_dir))


class CLaw:
    """``apo_{model}_{method}_step`` with the init (``apo_{model}_{base}_init``, base the method
    without ``_margin``) and state struct of its law."""

    def __init__(self, model: str, method: str, lib: Library | None = None):
        if model not in MODELS or method not in METHODS:
            raise ValueError(f"unknown law {model}/{method}")
        self.model, self.method = model, method
        self.base = method.removesuffix("_margin")
        self.lib = lib or library()
        self._init = self.lib.functions[f"{model}_{self.base}_init"]
        self._step = self.lib.functions[f"{model}_{method}_step"]
        self._cstate = self._init.new_state()
        self.n_obstacles = next((a["shape"][0] for a in self._step.entry["arguments"] if a["name"] == "obs"), 0)
        self._members = self.lib.manifest["types"][self._init.entry["state"]["c_type"]]["members"]
        self.ffi = self.lib.ffi
        self._dv = np.zeros(3)
        self._tau = np.zeros(3)
        self._shape_of = {m["name"]: tuple(m["shape"]) for m in self._members}
        self._call = None
        if self.lib.precision != "double":
            raise ValueError("CLaw drives the double-precision generation")

    # -- the interface ----------------------------------------------------------------------
    def init(self, *, n=None, omega_t=None, T=None, theta0=None) -> int:
        args = []
        if self.model == "cwh" and self.base == "aapf":
            args = [n, T, theta0]
        elif self.model == "saa":
            args = [omega_t] + ([T, theta0] if self.base == "aapf" else [])
        if any(a is None for a in args):
            raise TypeError(f"{self.model}_{self.base}_init needs " + ", ".join(
                a["name"] for a in self._init.entry["arguments"] if a["direction"] == "in"))
        return self._init(self._cstate, *args)[0]

    def horizon(self, T) -> int:
        """AAPF: a new transfer time for the velocity profile, estimates kept."""
        return self.lib.functions[f"{self.model}_aapf_horizon"](self._cstate, T)[0]

    def step(self, dt, x, xd, xf, xfd, obs=None, obs_v=None, P=None):
        if self._call is None:
            self._prepare()
        bufs = self._bufs
        np.copyto(bufs["x"], x)
        np.copyto(bufs["xd"], xd)
        np.copyto(bufs["xf"], xf)
        np.copyto(bufs["xfd"], xfd)
        if self.n_obstacles:
            if obs is None:
                raise TypeError(f"{self.model}_{self.method}_step needs {self.n_obstacles} obstacles")
            np.copyto(bufs["obs"], np.asarray(obs, float).reshape(-1))
            if obs_v is None:
                bufs["obs_v"].fill(0.0)
            else:
                np.copyto(bufs["obs_v"], np.asarray(obs_v, float).reshape(-1))
        if self.base == "apf":
            np.copyto(bufs["P"], np.eye(3).reshape(-1) if P is None else np.asarray(P, float).reshape(-1))
        if self._with_dt:
            status = self._call(self._cstate, float(dt), *self._ptrs)
        else:
            status = self._call(self._cstate, *self._ptrs)
        if status != 0:  # the C zeroed them
            self._dv.fill(0.0)
            self._tau.fill(0.0)
        return status, self._dv.copy(), (self._tau.copy() if self.model == "saa" else None)

    def _prepare(self) -> None:
        """Buffers and cffi pointers, made once (a closed loop calls step ~10^6 times)."""
        ffi = self.ffi
        entry = self._step.entry
        order = {"r": "x", "alpha": "x", "v": "xd", "rate": "xd", "rf": "xf", "alphaf": "xf", "vf": "xfd",
                 "ratef": "xfd", "obs": "obs", "obs_v": "obs_v", "P": "P"}
        self._bufs, ptrs = {}, []
        self._with_dt = False
        for a in entry["arguments"]:
            if a["name"] == "dt":
                self._with_dt = True
                continue
            if a["direction"] == "in":
                buf = np.zeros(int(np.prod(a["shape"])))
                self._bufs[order[a["name"]]] = buf
            else:
                buf = self._dv if a["name"] in ("dv", "dw") else self._tau
            ptrs.append(ffi.cast("double *", ffi.from_buffer(buf)))
        self._ptrs = ptrs
        self._call = getattr(self.lib.lib, entry["name"])

    @property
    def state(self) -> "_StateView":
        """The state struct as a read-only mapping (members converted when read)."""
        return _StateView(self)


class _StateView(Mapping):
    def __init__(self, law: CLaw):
        self._law = law

    def __getitem__(self, name):
        law = self._law
        shape = law._shape_of.get(name)
        if shape is None:
            raise KeyError(name)
        v = getattr(law._cstate, name)
        if not shape:
            return float(v)
        return np.frombuffer(law.ffi.buffer(v), dtype=np.float64).copy().reshape(shape)

    def __iter__(self):
        return iter(self._law._shape_of)

    def __len__(self):
        return len(self._law._shape_of)


def make_law(model: str, method: str, backend: str = "c", cfg=None, gen_dir: str | None = None):
    """A fresh law: ``backend`` "c" (the generated code) or "numpy" (the truth model)."""
    if backend == "c":
        return CLaw(model, method, library(gen_dir) if gen_dir else None)
    if backend == "numpy":
        from apogen.config import Config
        from apogen.harness.check.guidance_ref import NumpyLaw

        cfg = cfg or Config()
        return NumpyLaw(model, method, cfg.guidance[model], cfg.saa.inertia if model == "saa" else None)
    raise ValueError(f"unknown backend {backend!r}")


def c_law(model: str, method: str) -> CLaw:
    """Picklable law factory for campaigns: the generated C of ``generated/``."""
    return CLaw(model, method)
