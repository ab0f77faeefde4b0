"""The registry of emulation methods and what it tells about them (``design.md`` §2.4).

:data:`EMULATORS` maps a method name (case-insensitive) to its class; built-ins are listed in
:data:`BUILTIN_EMULATORS` (one line per method, imported on first use) and third-party methods
come from the ``nrtool.emulators`` entry-point group. Everything a harness needs to know about
a method (θ range, frame policy, fused step, harness defaults, help text) is the class's
:class:`~nrtool.emulate.base.Capabilities`, read through :func:`capabilities`.

Importing this module is cheap (no numpy); :func:`describe_methods` and :func:`method_help`
import every method's module (numpy, OpenCV, numba: a few hundred ms on a cold start), so a CLI
should call them only when the help is shown.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

from nrtool.core.registry import Registry

if TYPE_CHECKING:
    from nrtool.emulate.base import Capabilities, Emulator, EmulatorConfig

__all__ = [
    "BUILTIN_EMULATORS",
    "EMULATORS",
    "EmulatorClass",
    "MethodInfo",
    "capabilities",
    "describe_methods",
    "emulator_class",
    "method_help",
    "method_names",
]


class EmulatorClass(Protocol):
    """An emulator class: its declarations and ``cls(config, rng) -> Emulator``."""

    name: ClassVar[str]
    emits_first: ClassVar[bool]
    Config: ClassVar[type[EmulatorConfig]]
    capabilities: ClassVar[Capabilities]

    def __call__(self, config: Any = None, rng: Any = None) -> Emulator:
        """Build the emulator (``config``: the method's ``Config``; ``rng``: a Generator)."""
        ...


#: Built-in methods, in the order of listings (help, bench): name → ``"module:Class"``.
BUILTIN_EMULATORS: tuple[tuple[str, str], ...] = (
    ("m0", "nrtool.emulate.frame_diff:M0Grayscale"),
    ("m1", "nrtool.emulate.frame_diff:M1RgbDiff"),
    ("m2", "nrtool.emulate.frame_diff:M2BlurDiff"),
    ("m3", "nrtool.emulate.frame_diff:M3LogDiff"),
    ("m4", "nrtool.emulate.luma_log:M4LumaLog"),
    ("m5", "nrtool.emulate.pydvs:M5PyDvs"),
    ("dvs", "nrtool.emulate.dvs:DvsEmulator"),
)

#: Emulation methods by name; values are emulator classes ``cls(config, rng)``.
EMULATORS: Registry[EmulatorClass] = Registry("emulation method", group="nrtool.emulators")
for _name, _target in BUILTIN_EMULATORS:
    EMULATORS.register_lazy(_name, _target)


@dataclass(frozen=True, slots=True)
class MethodInfo:
    """One line of the method listing.

    Attributes:
        name: registry name (lower case).
        description: the declared one-line description.
        default_theta: θ of the default config.
        theta_unit: its unit.
        origin: ``"nrtool (module:Class)"`` or ``"entry point module:Class"``.
    """

    name: str
    description: str
    default_theta: float
    theta_unit: str
    origin: str


def emulator_class(method: str) -> EmulatorClass:
    """The class registered as ``method`` (any case, surrounding spaces ignored).

    Raises:
        UnknownPluginError: no such method (the message lists the methods and close matches).
    """
    return EMULATORS.get(method.strip().lower())


def capabilities(method: str) -> Capabilities:
    """The declaration of ``method`` (see :func:`emulator_class`)."""
    return emulator_class(method).capabilities


def method_names() -> list[str]:
    """Every registered method: the built-ins in :data:`BUILTIN_EMULATORS` order, then plugins."""
    builtin = [name for name, _ in BUILTIN_EMULATORS]
    return builtin + sorted(n for n in EMULATORS.names() if n not in builtin)


def describe_methods() -> list[MethodInfo]:
    """Every method with its description, default θ and unit (imports every method module)."""
    out = []
    for name in method_names():
        cls = emulator_class(name)
        cfg = cls.Config()
        caps = cls.capabilities
        out.append(
            MethodInfo(
                name,
                caps.description.strip(),
                float(cfg.theta),
                caps.theta_range(cfg).unit,
                EMULATORS.origin(name),
            )
        )
    return out


def method_help() -> str:
    """The method list for a CLI help text: ``"m0: … (θ 28 grey levels); m1: …"``."""
    return "; ".join(
        f"{m.name}: {m.description} (θ {m.default_theta:g} {m.theta_unit})"
        for m in describe_methods()
    )
