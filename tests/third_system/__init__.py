"""A third system, entirely outside the package: a free-flying box with one thruster along x.

The plug-in a test registers (``tsrsim.systems.register(PLUGIN)``) to run the box through
``tsrsim run``, ``summary``, ``plot`` and ``replay --verify`` with no edit to shared code:
its scenario block (:class:`BoxConfig`, the ``box:`` key), its system (:mod:`.system`, model
``box.xml``), a PD law (:mod:`.pd`) and a figure (:mod:`.figures`). Metrics: None, the common
ones of ``tsrsim summary``.
"""
from __future__ import annotations

from dataclasses import dataclass

from tsrsim.scenario.typed import spec
from tsrsim.systems import SystemPlugin


@dataclass(frozen=True)
class BoxConfig:
    mass_kg: float = spec(2.0, doc="mass of the box, kg", gt=0.0)
    thrust_limit_N: float = spec(1.0, doc="limit on |thrust|, N", gt=0.0)
    x0_m: float = spec(0.0, doc="initial position along x, m")
    v0_m_s: float = spec(0.0, doc="initial velocity along x, m/s")


PLUGIN = SystemPlugin(
    name="box",
    summary="free-flying box with one thruster along x (a test's third system)",
    config=BoxConfig,
    system="tests.third_system.system:BoxSystem",
    controllers=("tests.third_system.pd",),
    metrics=None,
    figures=("tests.third_system.figures",),
)
