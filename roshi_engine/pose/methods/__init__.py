"""The pose-method registry: `run_method(name, inputs, config) -> PoseResult`.

| name | module (`roshi_engine.pose.methods.*`) | what |
|---|---|---|
| imu-naive | imu_baselines | the paper's IMU-only baseline: IMU bones, root a fixed offset below the head |
| imu-root | imu_baselines | "IMU + EgoAllo root": IMU bones, root from the CPF through the spine chain |
| roshi-opt | optimize | optimisation of the IMU bones against the head trajectory |
| egoallo | diffusion | EgoAllo: the motion prior conditioned on the head trajectory only |
| roshi | diffusion | RoSHI: the prior guided by the IMU bone orientations |

Methods are found lazily by module name, so a missing module (or one of its dependencies) only
fails when that method is asked for, with a one-line `RoshiError`. A method module provides, for
a method `name`, the first of: a dict `METHODS[name]`, a function `run_<name with - as _>`
(`run_imu_naive`, `run_roshi_opt`, `run_egoallo`, ...), or a function `run`; each is called as
`f(inputs, config)` (a `run` taking three parameters as `run(name, inputs, config)`) and returns
a `PoseResult`.
"""

from __future__ import annotations

import importlib
import inspect
import json
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Callable, Literal, Mapping

from roshi_engine.errors import RoshiError

if TYPE_CHECKING:
    from roshi_engine.pose.inputs import PoseInputs
    from roshi_engine.pose.result import PoseResult

__all__ = [
    "METHOD_NAMES",
    "METHOD_MODULES",
    "METHOD_DESCRIPTIONS",
    "MethodConfig",
    "MethodCancelled",
    "MethodUnavailable",
    "resolve_method",
    "method_available",
    "available_methods",
    "run_method",
]

METHOD_NAMES: tuple[str, ...] = ("imu-naive", "imu-root", "roshi-opt", "egoallo", "roshi")
"""Every pose method, in the paper's table order (baselines first)."""

METHOD_MODULES: dict[str, str] = {
    "imu-naive": "roshi_engine.pose.methods.imu_baselines",
    "imu-root": "roshi_engine.pose.methods.imu_baselines",
    "roshi-opt": "roshi_engine.pose.methods.optimize",
    "egoallo": "roshi_engine.pose.methods.diffusion",
    "roshi": "roshi_engine.pose.methods.diffusion",
}
"""Method name -> the module that implements it (imported on first use)."""

METHOD_DESCRIPTIONS: dict[str, str] = {
    "imu-naive": "IMU bones; root a fixed distance below the head (the paper's IMU-only baseline)",
    "imu-root": "IMU bones; root from the head through the spine chain (IMU + EgoAllo root)",
    "roshi-opt": "IMU bones and head trajectory fitted by optimisation",
    "egoallo": "motion prior conditioned on the head trajectory only (EgoAllo)",
    "roshi": "motion prior conditioned on the head, guided by the IMU bones (RoSHI)",
}


class MethodCancelled(Exception):
    """Raised inside a method when its config's `cancel()` returned True."""


class MethodUnavailable(RoshiError):
    """The method's module (or a dependency of it) is not installed."""


@dataclass(frozen=True)
class MethodConfig:
    """How to run a method (everything but the inputs)."""

    device: Literal["cpu", "cuda"] = "cpu"
    """Torch device for methods that use one."""
    prior_path: str | None = None
    """Motion prior checkpoint (folder); None = the shipped prior."""
    seed: int = 0
    """Random seed (diffusion sampling)."""
    params: Mapping[str, Any] = field(default_factory=dict)
    """Method parameters (JSON-ready values); unknown keys are an error in each method."""
    progress: Callable[[float, str], None] | None = None
    """Called with (fraction 0..1, message) as the method advances."""
    cancel: Callable[[], bool] | None = None
    """Polled by methods; True asks them to stop (`MethodCancelled`)."""

    def __post_init__(self) -> None:
        if self.device not in ("cpu", "cuda"):
            raise RoshiError(f"unknown device {self.device!r}; use cpu or cuda", field="device")
        object.__setattr__(self, "params", dict(self.params))

    def report(self, fraction: float, message: str = "") -> None:
        """Forward progress to the callback (if any), fraction clipped to [0, 1]."""
        if self.progress is not None:
            self.progress(min(1.0, max(0.0, float(fraction))), message)

    def check_cancel(self) -> None:
        """Raise `MethodCancelled` when the cancel callable says so."""
        if self.cancel is not None and self.cancel():
            raise MethodCancelled("cancelled")

    def param(self, name: str, default: Any) -> Any:
        """`params[name]`, else `default`."""
        return self.params.get(name, default)

    def with_params(self, **params: Any) -> MethodConfig:
        """A copy with `params` updated."""
        return replace(self, params={**self.params, **params})

    def identity(self) -> str:
        """JSON of what a result depends on besides the inputs and the method: params, seed,
        prior path (the skip-if-unchanged key of `pose.process`)."""
        return json.dumps({"params": self.params, "seed": int(self.seed),
                           "prior_path": self.prior_path}, sort_keys=True, default=str)


def _check_name(name: str) -> None:
    if name not in METHOD_NAMES:
        raise RoshiError(f"unknown pose method {name!r}; use one of {', '.join(METHOD_NAMES)}",
                         field="method")


def resolve_method(name: str) -> Callable[[Any, MethodConfig], Any]:
    """The callable `(inputs, config) -> PoseResult` of method `name` (module docstring).

    Raises RoshiError for an unknown name, `MethodUnavailable` when its module or one of the
    module's imports is missing, or when the module provides no entry point for the name."""
    _check_name(name)
    mod_name = METHOD_MODULES[name]
    try:
        mod = importlib.import_module(mod_name)
    except ModuleNotFoundError as e:
        if e.name == mod_name:
            raise MethodUnavailable(f"pose method {name!r} is not available: module {mod_name} "
                                    "is not part of this installation",
                                    hint=f"available: {', '.join(available_methods())}") from None
        raise MethodUnavailable(f"pose method {name!r} needs the Python module {e.name!r}, "
                                "which is not installed") from None
    table = getattr(mod, "METHODS", None)
    if isinstance(table, Mapping) and callable(table.get(name)):
        return table[name]
    fn = getattr(mod, "run_" + name.replace("-", "_"), None)
    if callable(fn):
        return fn
    run = getattr(mod, "run", None)
    if callable(run):
        try:
            n_args = len(inspect.signature(run).parameters)
        except (TypeError, ValueError):
            n_args = 2
        if n_args >= 3:
            return lambda inputs, config: run(name, inputs, config)
        return run
    raise MethodUnavailable(f"pose method {name!r}: module {mod_name} has no entry point "
                            f"(METHODS[{name!r}], run_{name.replace('-', '_')} or run)")


def method_available(name: str) -> bool:
    """Whether `resolve_method(name)` succeeds (imports the module)."""
    try:
        resolve_method(name)
    except RoshiError:
        return False
    return True


def available_methods() -> list[str]:
    """Method names whose module file is present (no import)."""
    import importlib.util
    out = []
    for n in METHOD_NAMES:
        try:
            if importlib.util.find_spec(METHOD_MODULES[n]) is not None:
                out.append(n)
        except (ImportError, ValueError):
            pass
    return out


def run_method(name: str, inputs: PoseInputs, config: MethodConfig | None = None) -> PoseResult:
    """Run pose method `name` on `inputs` and return its `PoseResult` (not saved)."""
    from roshi_engine.pose.result import PoseResult
    config = config or MethodConfig()
    fn = resolve_method(name)
    config.check_cancel()
    result = fn(inputs, config)
    if not isinstance(result, PoseResult):
        raise TypeError(f"pose method {name!r} returned {type(result).__name__}, "
                        "not a PoseResult")
    if result.method != name:
        raise ValueError(f"pose method {name!r} returned a result labelled {result.method!r}")
    return result
