"""The physics world: one pybullet client per :class:`World`, always addressed by its id.

Every pybullet call in :mod:`nrtool.sim` passes ``physicsClientId=world.cid`` explicitly
(movement_primitives' convention), so several worlds can coexist in one process and nothing
depends on pybullet's implicit "current client". The default is ``DIRECT`` (headless, CPU).
Determinism (``simulation.md`` §6): a fresh world (or :meth:`World.reset`) before every trial,
bodies created in a fixed order, no ``restoreState`` with active contacts.
"""

from __future__ import annotations

import contextlib
from types import TracebackType
from typing import Self

from nrtool.errors import SimError
from nrtool.sim._pybullet import pb, quiet_stdio

__all__ = ["World"]


class World:
    """A pybullet physics client (context manager).

    Args:
        physics_hz: fixed time step rate [Hz] (default 240).
        gravity: gravity along −z [m/s²].
        gui: open the GUI instead of DIRECT (interactive debugging only).
    """

    def __init__(self, physics_hz: float = 240.0, gravity: float = 9.81, gui: bool = False) -> None:
        if physics_hz <= 0:
            msg = f"physics_hz must be > 0, got {physics_hz}"
            raise SimError(msg)
        self.physics_hz = float(physics_hz)
        self.gravity = float(gravity)
        self._gui = gui
        self.cid = -1

    # -- lifecycle ------------------------------------------------------------------------

    def connect(self) -> Self:
        """Open the client (idempotent) and configure it."""
        if self.cid >= 0:
            return self
        cid = pb.connect(pb.GUI if self._gui else pb.DIRECT)
        if cid < 0:
            msg = "pybullet could not open a physics client"
            raise SimError(msg)
        self.cid = int(cid)
        self._configure()
        return self

    def _configure(self) -> None:
        pb.setTimeStep(1.0 / self.physics_hz, physicsClientId=self.cid)
        pb.setGravity(0.0, 0.0, -self.gravity, physicsClientId=self.cid)
        # Fixed solver settings: determinism does not depend on pybullet defaults drifting.
        pb.setPhysicsEngineParameter(
            numSolverIterations=50, deterministicOverlappingPairs=1, physicsClientId=self.cid
        )

    def reset(self) -> None:
        """Remove every body and texture (``resetSimulation``) and reapply the settings."""
        self._require()
        pb.resetSimulation(physicsClientId=self.cid)
        self._configure()

    def close(self) -> None:
        """Disconnect (idempotent)."""
        if self.cid >= 0:
            # quiet: a loaded eglRenderer plugin prints "Destroy EGL OpenGL window." on stdout
            with contextlib.suppress(pb.error), quiet_stdio():
                pb.disconnect(physicsClientId=self.cid)
            self.cid = -1

    def __enter__(self) -> Self:
        return self.connect()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __del__(self) -> None:
        # Safety net for worlds that were never closed; normal code uses ``with``.
        with contextlib.suppress(Exception):
            self.close()

    # -- helpers --------------------------------------------------------------------------

    def _require(self) -> None:
        if self.cid < 0:
            msg = "World is not connected; use 'with World() as world:'"
            raise SimError(msg)

    @property
    def connected(self) -> bool:
        """The client is open."""
        return self.cid >= 0 and bool(pb.isConnected(physicsClientId=self.cid))

    @property
    def dt(self) -> float:
        """Physics time step [s]."""
        return 1.0 / self.physics_hz

    def step(self) -> None:
        """Advance the physics by one time step."""
        pb.stepSimulation(physicsClientId=self.cid)
