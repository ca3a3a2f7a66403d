"""Build a controller from its config: surfaces, reaching laws and differentiator by name."""

from __future__ import annotations

import numpy as np

from orchard_hil.control.config import ControllerConfig, ReachingKind, SurfaceKind
from orchard_hil.control.differentiator import LinearDifferentiator
from orchard_hil.control.dual_loop import DualLoopController
from orchard_hil.control.reaching import (
    DoublePowerReaching,
    ExponentialReaching,
    ImprovedDoublePowerReaching,
    PowerReaching,
    ReachingLaw,
)
from orchard_hil.control.surfaces import IntegralSurface, LinearSurface, Surface, TvitsmSurface
from orchard_hil.control.types import Controller
from orchard_hil.errors import OrchardHilError


def make_reaching_law(config: ControllerConfig, channel: int) -> ReachingLaw:
    """The reaching law of ``channel`` (0: x, 1: y, 2: theta) with that channel's gains."""
    b = config.boundary_layer
    law = config.reaching_law
    if law is ReachingKind.ERL:
        e = config.erl
        return ExponentialReaching(e.k11[channel], e.k12[channel], b)
    if law is ReachingKind.PRL:
        p = config.prl
        return PowerReaching(p.k21[channel], p.a21[channel], b)
    if law is ReachingKind.DPRL:
        d = config.dprl
        return DoublePowerReaching(d.k31[channel], d.k32[channel], d.a31[channel], d.b31[channel], b)
    g = config.improved_dprl
    return ImprovedDoublePowerReaching(
        g.k41[channel], g.k42[channel], g.k43[channel], g.a41[channel], g.k44[channel], g.b41[channel], b
    )


def make_surface(config: ControllerConfig, channel: int) -> Surface:
    """The sliding surface of ``channel`` (0: x, 1: y, 2: theta)."""
    c = config.channels
    k, xi = c.k[channel], c.xi[channel]
    smc_k = (config.smc_gain or c.k)[channel]
    if config.surface is SurfaceKind.TVITSM:
        if channel == 2 and not config.inner_integral:
            return LinearSurface(1.0)  # s3 = theta_e (docs/CONTROL_LAW.md section 5, inner_integral = false)
        return TvitsmSurface(
            k,
            xi,
            c.rho[channel],
            c.lam[channel],
            c.eps[channel],
            config.phi,
            config.subtract_initial_error[channel],
            config.p_branch == "plus",
        )
    if config.surface is SurfaceKind.SMC:
        return LinearSurface(smc_k)
    if config.surface is SurfaceKind.ISMC:
        return IntegralSurface(k, xi, 1.0)
    return IntegralSurface(k, xi, config.itsmc_p)


def make_controller(config: ControllerConfig, path: np.ndarray | None = None) -> Controller:
    """The controller ``config`` names. The pure pursuit baseline needs the reference ``path``
    (an (N, 2) array of points, e.g. ``trajectory.path_points(config.pure_pursuit.path_step)``)."""
    if config.kind == "pure_pursuit":
        from orchard_hil.control.pure_pursuit import RegulatedPurePursuit

        if path is None:
            raise OrchardHilError("the pure pursuit controller needs the reference path")
        return RegulatedPurePursuit(config.pure_pursuit, path)
    surfaces = (make_surface(config, 0), make_surface(config, 1), make_surface(config, 2))
    laws = (make_reaching_law(config, 0), make_reaching_law(config, 1), make_reaching_law(config, 2))
    differentiator = LinearDifferentiator(config.differentiator_r, config.differentiator_init)
    lag = config.delay.actuator_time_constant if config.delay.active else 0.0  # Eq. (D11)
    return DualLoopController(
        config.name,
        surfaces,
        laws,
        differentiator,
        config.anti_windup,
        config.heading_hold_speed,
        lag,
        config.rest_guard_speed,
    )
