"""Validation case "muller": the pseudo-2D bubbling bed of Müller et al. (MRI measurements;
Powder Technol. 184 (2008) 241-253), CFD-DEM (VALIDATION.md section 6, issue 13).

Set-up (MFIX-Exa's benchmark input, as the issue states it): a box 44 mm wide (x), 120 mm
tall (y, up), 10 mm deep (z), 16 x 44 x 4 fluid cells; 9240 spheres of d = 1.2 mm, 1000
kg/m^3; LSD contacts k_n = 110 N/m, e = 0.95, mu = 0.1, k_t/k_n = 2/7 with particles and
walls, dt = t_c / 20; air (1.2 kg/m^3, 1.8e-5 Pa s), Gidaspow drag; no-slip walls, the gas
entering through the bottom with a superficial velocity ramped from 0.3 to U = 0.6 m/s over
1 s, a pressure outlet on top. The bed is first settled without gas (particles placed at
random below 70 mm, dropped until at rest: about 32 mm deep).

Measured:
- bed pressure drop: the mean pressure on the distributor (extrapolated from the two cell
  layers above it) minus the outlet's, less the gas column's own weight, over the weight of the particles per area,
  W/A = 186 Pa (time average over the second half of the run; MFIX-Exa's regression value
  is 1.032);
- bed expansion: the mean height of the particles over the settled bed's;
- budgets: the particle count; the largest per-cell continuity residual of any fluid step;
  the gas volume balance (inflow - outflow = d/dt int eps dV) over the run;
- (full mode) void fraction = 1 - time-averaged solids fraction in 2 mm slabs at 16.4 and
  31.2 mm (full depth, 2 mm x-bins, particles binned by centre), and the mass-weighted
  vertical particle velocity in a 1 mm slab at 19.9 mm, read at the data's x, against
  ../shared/data/muller_fluidized_bed (the project's copy: cases/data/muller/).

Quick mode (CI): 1.5 s (pressure drop, expansion, budgets). Full mode (report): 18 s,
averaging the last 15 s, with the profile metrics of the issue.
"""

from __future__ import annotations

import math

import numpy as np

from ..fluid.coupling import FluidCoupling
from ..geometry.domain import Domain
from ..geometry.fill import random_fill
from ..geometry.walls import PlaneWall
from ..landing import landing_tolerance
from ..materials import ContactModel, LinearSpringDashpot, Material
from ..simulation import Simulation
from .metrics import CaseResult
from .schemes import apply_scheme

WIDTH, HEIGHT, DEPTH = 0.044, 0.120, 0.010          # [m]
CELLS = (16, 44, 4)
COUNT, DIAMETER, DENSITY = 9240, 1.2e-3, 1000.0
K_N, RESTITUTION, FRICTION = 110.0, 0.95, 0.1
TCOLL_RATIO = 20.0
GAS_DENSITY, GAS_VISCOSITY = 1.2, 1.8e-5
GRAVITY = 9.81
U_START, U_FINAL, RAMP_TIME = 0.3, 0.6, 1.0
PRESSURE_RANGE = (0.95, 1.08)
"""Accepted dp / (W/A) (the issue's gate; MFIX-Exa's regression value is 1.032)."""
EXPANSION_MIN = 1.02
"""Least mean height of the fluidized bed over the settled bed's: above U_mf (Wen-Yu 0.338
m/s) the bed must expand; the value is a floor, not a prediction."""

QUICK = dict(t_end=1.5, average_from=0.75, sample_every=0.01)
FULL = dict(t_end=18.0, average_from=3.0, sample_every=0.005)


def contact_model() -> ContactModel:
    law = LinearSpringDashpot(k_n=K_N, restitution=RESTITUTION, friction=FRICTION,
                              k_t_ratio=2.0 / 7.0)
    return ContactModel(law, law)


def _walls() -> list[PlaneWall]:
    lo, hi = (0.0, 0.0, 0.0), (WIDTH, HEIGHT, DEPTH)
    walls = []
    for axis in range(3):
        for side, point in ((0, lo), (1, hi)):
            normal = [0.0, 0.0, 0.0]
            normal[axis] = 1.0 if side == 0 else -1.0
            p = [0.0, 0.0, 0.0]
            p[axis] = point[axis]
            walls.append(PlaneWall(tuple(p), tuple(normal), name=f"{'xyz'[axis]}{'-+'[side]}"))
    return walls


def fluid(u_final: float = U_FINAL, drag: str = "gidaspow", filter_width: float = 0.0,
          pressure_solver: str = "amg") -> FluidCoupling:
    """The gas of the case: inflow ramped from 0.3 m/s to ``u_final`` over 1 s."""
    ramp = [[0.0, min(U_START, u_final)], [RAMP_TIME, u_final]]
    return FluidCoupling(cells=list(CELLS), density=GAS_DENSITY, viscosity=GAS_VISCOSITY,
                         drag=drag, filter_width=filter_width, pressure_solver=pressure_solver,
                         boundaries=[{"face": "y-", "type": "inflow",
                                      "velocity": [0.0, u_final, 0.0], "ramp": ramp},
                                     {"face": "y+", "type": "outlet", "pressure": 0.0}])


def simulation(threads: int | None = None, coupled: FluidCoupling | None = None,
               ordering="cell") -> Simulation:
    """The box with its walls (and the gas ``coupled``, if given), no particles; ``ordering``
    as :class:`~grainflow.simulation.Simulation`'s."""
    return Simulation(Domain((0.0, 0.0, 0.0), (WIDTH, HEIGHT, DEPTH)),
                      [Material("bead", DENSITY)], contact_model(),
                      gravity=(0.0, -GRAVITY, 0.0), walls=_walls(), tcoll_ratio=TCOLL_RATIO,
                      threads=threads, ordering=ordering, fluid=coupled)


def settle(threads: int | None = None, seed: int = 1, max_time: float = 1.0) -> dict:
    """The settled bed without gas: positions, velocities, spins, the mean particle height
    and the time it took [s]."""
    sim = simulation(threads)
    r = np.full(COUNT, 0.5 * DIAMETER)
    x = random_fill((0.0, 0.0, 0.0), (WIDTH, 0.070, DEPTH), r, seed=seed)
    sim.add_particles(x, r)
    m = float(sim.state.mass[0])
    while sim.time < max_time:
        sim.run(time=0.05)
        ke = sim.diagnostics()["kinetic_energy"] / COUNT
        if sim.time >= 0.2 and ke < 1e-6 * m * GRAVITY * DIAMETER:
            break
    st = sim.state
    return {"x": st.x.copy(), "v": st.v.copy(), "omega": st.omega.copy(),
            "mean_height": float(st.x[:, 1].mean()), "settle_time": sim.time}


def slab_profiles(x, v, mass, heights, thickness, bins):
    """Per height: the solids volume fraction in x-bins of the slab |y - h| < thickness/2
    (full depth, particles binned by centre), and the mass-weighted mean vertical velocity
    there (nan in an empty bin). ``bins``: x edges [m]."""
    volume = math.pi * DIAMETER ** 3 / 6.0
    out = []
    for h, t in zip(heights, thickness):
        inside = np.abs(x[:, 1] - h) < 0.5 * t
        idx = np.clip(np.digitize(x[inside, 0], bins) - 1, 0, len(bins) - 2)
        count = np.bincount(idx, minlength=len(bins) - 1).astype(float)
        m = np.bincount(idx, weights=mass[inside], minlength=len(bins) - 1)
        mv = np.bincount(idx, weights=mass[inside] * v[inside, 1], minlength=len(bins) - 1)
        widths = np.diff(bins)
        out.append((count * volume / (widths * t * DEPTH), m, mv))
    return out


BLOCK = 0.5
"""Length [s] of the blocks of the averaging window whose sums :func:`measure` also keeps
(``blocks``), so that the halves of any window made of whole blocks can be compared
(:func:`block_halves_gaps`)."""


def measure(quick: bool = True, threads: int | None = None, u_final: float = U_FINAL,
            filter_width: float = 0.0, bed: dict | None = None,
            t_end: float | None = None, on_block=None, scheme: str = "euler") -> dict:
    """Settle the bed (unless ``bed`` is given), then run the coupled bed and sample it;
    ``t_end`` [s] replaces the mode's end time (a longer averaging window, from the mode's
    ``average_from``). ``on_block(data)``, if given, is called with the measurement so far
    (the dict this function returns, ``"complete": False``) each time a BLOCK of the window
    is complete, so a long run that fails keeps what it measured. ``scheme``: one of
    :data:`FLUID_SCHEMES` (:func:`apply_fluid_scheme`)."""
    mode = dict(QUICK if quick else FULL)
    if t_end is not None:
        if not t_end > mode["average_from"]:
            raise ValueError(f"t_end: must exceed the averaging start "
                             f"{mode['average_from']} s, got {t_end}")
        mode["t_end"] = float(t_end)
    if scheme not in FLUID_SCHEMES:
        raise ValueError(f"scheme: the muller case runs {', '.join(FLUID_SCHEMES)} (the "
                         f"fluid coupling refuses the others), not {scheme!r}")
    bed = bed or settle(threads)
    gas = fluid(u_final, filter_width=filter_width)
    sim = simulation(threads, gas)
    apply_fluid_scheme(sim, scheme)
    sim.add_particles(bed["x"], np.full(COUNT, 0.5 * DIAMETER), velocities=bed["v"])
    sim.state.omega[:] = bed["omega"]
    bins = np.linspace(0.0, WIDTH, 23)
    heights, thickness = (0.0164, 0.0312, 0.0199), (0.002, 0.002, 0.001)
    sums = [np.zeros(len(bins) - 1) for _ in range(3 * 3)]
    halves = {0: [np.zeros(len(bins) - 1) for _ in range(9)],
              1: [np.zeros(len(bins) - 1) for _ in range(9)]}
    samples = {"t": [], "dp": [], "mean_height": [], "residual": [], "iterations": []}
    volume_in = gross_in = 0.0
    worst_residual = 0.0
    eps_integral_0 = float(gas.gas.eps.sum()) * gas.grid.cell_volume
    count = [0, 0]
    blocks = {}
    n_blocks = max(1, math.ceil((mode["t_end"] - mode["average_from"]) / BLOCK - 1e-9))
    t_mid = 0.5 * (mode["average_from"] + mode["t_end"])
    first = True

    def result(complete: bool) -> dict:
        """The measurement so far."""
        return {"samples": {k: np.array(v) for k, v in samples.items()}, "bins": bins,
                "heights": heights, "sums": sums, "halves": halves, "counts": list(count),
                "n_avg": count[0] + count[1], "mode": mode,
                "bed": {k: bed[k] for k in ("mean_height", "settle_time")},
                "particles": sim.state.n, "worst_residual": worst_residual,
                "volume_in": volume_in, "gross_in": gross_in,
                "volume_change": float(gas.gas.eps.sum()) * gas.grid.cell_volume
                - eps_integral_0,
                "fluid_steps": gas.steps, "steps": sim.step_count, "u_final": u_final,
                "filter_width": filter_width, "blocks": blocks, "complete": complete,
                "time": sim.time}

    while sim.time < mode["t_end"] - landing_tolerance(mode["t_end"]):
        target = min(mode["t_end"], sim.time + mode["sample_every"])
        while sim.time < target - landing_tolerance(target):
            sim.fluid.step(sim, target)
            if first:
                eps_integral_0 = float(gas.gas.eps.sum()) * gas.grid.cell_volume
                first = False
            else:
                volume_in -= gas.last["outflow"] * gas.gas.dt
                gross_in += gas.gas.inflow() * gas.gas.dt
            worst_residual = max(worst_residual, gas.last["continuity_residual"])
        st = sim.state
        samples["t"].append(sim.time)
        samples["dp"].append(gas.bed_pressure_drop())
        samples["mean_height"].append(float(st.x[:, 1].mean()))
        samples["iterations"].append(gas.last["iterations"])
        if sim.time >= mode["average_from"] - 1e-12:
            prof = slab_profiles(st.x, st.v, st.mass, heights, thickness, bins)
            half = 0 if sim.time < t_mid else 1
            # (the first sample, at the averaging start to round-off, is block 0's)
            block = min(max(0, int((sim.time - mode["average_from"]) // BLOCK)), n_blocks - 1)
            if on_block is not None and block > 0 and block not in blocks:
                on_block(result(complete=False))  # every block so far is whole
            if block not in blocks:
                blocks[block] = [[np.zeros(len(bins) - 1) for _ in range(9)], 0]
            for k, (phi, m, mv) in enumerate(prof):
                for j, a in enumerate((phi, m, mv)):
                    sums[3 * k + j] += a
                    halves[half][3 * k + j] += a
                    blocks[block][0][3 * k + j] += a
            count[half] += 1
            blocks[block][1] += 1
    return result(complete=True)


FLUID_SCHEMES = ("euler", "multirate", "adaptive")
"""The schemes the fluid coupling takes (``FluidCoupling._check_scheme``: euler-free's exact
flights do not book the fluid impulse; the adaptive scheme without a reused start force)."""


def apply_fluid_scheme(sim, scheme: str) -> None:
    """Set ``sim``'s scheme (one of :data:`FLUID_SCHEMES`) at its default parameters, the
    adaptive one without reusing the start force (its force of the step before was taken at
    another velocity, which the frozen fluid force F = C - B v depends on)."""
    if scheme == "adaptive":
        from ..integrators.adaptive import AdaptiveIntegrator
        sim.integrator = AdaptiveIntegrator(reuse_force=False)
    else:
        apply_scheme(sim, scheme)


def _folded_blocks(data: dict) -> dict:
    """The run's blocks, a block -1 of older runs (the window's first sample) folded into
    block 0."""
    blocks = dict(data["blocks"])
    for b in [b for b in blocks if b < 0]:
        early, n_early = blocks.pop(b)
        blocks[0] = [[x + y for x, y in zip(blocks[0][0], early)], blocks[0][1] + n_early]
    return blocks


def window_data(data: dict, first: int, last: int) -> dict:
    """The measurement of :func:`measure` as if its run had ended at the end of block
    ``last`` - 1 and averaged over the blocks ``first`` .. ``last`` - 1 (an even number):
    window sums, halves and counts from the blocks, the series cut at the window's end (so
    :func:`evaluate`'s pressure drop and expansion average the second half of the run up to
    there); the run-wide budgets (continuity residual, gas volume balance) are kept. The
    first sample of the window belongs to block 0."""
    if (last - first) % 2 or last <= first:
        raise ValueError(f"need an even, positive number of blocks, got {first} .. {last}")
    blocks = _folded_blocks(data)
    mid = (first + last) // 2

    def summed(lo, hi):
        return ([sum(blocks[b][0][k] for b in range(lo, hi)) for k in range(9)],
                sum(blocks[b][1] for b in range(lo, hi)))

    (h0, n0), (h1, n1) = summed(first, mid), summed(mid, last)
    mode = dict(data["mode"])
    mode["average_from"] = data["mode"]["average_from"] + first * BLOCK
    # (the run's last block may be shorter than BLOCK: the window ends where the run did)
    mode["t_end"] = min(data["mode"]["t_end"], data["mode"]["average_from"] + last * BLOCK)
    keep = data["samples"]["t"] <= mode["t_end"] + 1e-9
    out = dict(data)
    out.update({"samples": {k: v[keep] if len(v) == len(keep) else v
                            for k, v in data["samples"].items()},
                "sums": [x + y for x, y in zip(h0, h1)], "halves": {0: h0, 1: h1},
                "counts": [n0, n1], "n_avg": n0 + n1, "mode": mode,
                "blocks": {b - first: blocks[b] for b in range(first, last)}})
    return out


def block_halves_gaps(data: dict, first: int, last: int) -> tuple[float, float]:
    """(void fraction gap [-], velocity gap [m/s]) between the halves of the window made of
    the blocks ``first`` .. ``last`` - 1 of :func:`measure` (BLOCK seconds each from the
    averaging start; an even number of blocks: :func:`window_data`), as :func:`evaluate`
    compares the halves of the whole window."""
    return halves_gaps(window_data(data, first, last))


def halves_gaps(data: dict) -> tuple[float, float]:
    """(void fraction gap [-], velocity gap [m/s]) between the two halves of a measurement's
    window (``data["halves"]``, ``data["counts"]``): the largest difference of the void
    fraction profiles at either height and of the velocity profile."""
    h = data["halves"]
    a = _profiles(data, h[0], max(data["counts"][0], 1))
    b = _profiles(data, h[1], max(data["counts"][1], 1))
    void_gap = max(float(np.nanmax(np.abs(a[1] - b[1]))), float(np.nanmax(np.abs(a[2] - b[2]))))
    vel_gap = float(np.nanmax(np.abs(np.nan_to_num(a[3]) - np.nan_to_num(b[3]))))
    return void_gap, vel_gap


def wen_yu_minimum_fluidization() -> float:
    """U_mf [m/s] of the Wen & Yu (1966) correlation, Re_mf = sqrt(33.7^2 + 0.0408 Ar) -
    33.7, Ar = d^3 rho_g (rho_p - rho_g) g / mu^2 (0.338 m/s for these particles)."""
    ar = DIAMETER ** 3 * GAS_DENSITY * (DENSITY - GAS_DENSITY) * GRAVITY / GAS_VISCOSITY ** 2
    re = math.sqrt(33.7 ** 2 + 0.0408 * ar) - 33.7
    return re * GAS_VISCOSITY / (GAS_DENSITY * DIAMETER)


def ergun_minimum_fluidization(eps: float) -> float:
    """U_mf [m/s] where Ergun's pressure gradient equals the bed's buoyant weight,
    (1 - eps)(rho_p - rho_g) g: 1.75 Re^2 / eps^3 + 150 (1 - eps) Re / eps^3 = Ar."""
    ar = DIAMETER ** 3 * GAS_DENSITY * (DENSITY - GAS_DENSITY) * GRAVITY / GAS_VISCOSITY ** 2
    a, b = 1.75 / eps ** 3, 150.0 * (1.0 - eps) / eps ** 3
    re = (-b + math.sqrt(b * b + 4.0 * a * ar)) / (2.0 * a)
    return re * GAS_VISCOSITY / (GAS_DENSITY * DIAMETER)


def minimum_fluidization(threads: int | None = None, ramp_time: float = 0.8,
                         count: int = COUNT // 4, seed: int = 3) -> dict:
    """The Müller particles in a column periodic in x and z (11 x 60 x 10 mm, 4 x 22 x 4
    cells; a quarter of the bed: the same depth of bed), settled without gas, then the gas
    ramped linearly from 0 to 0.6 m/s over ``ramp_time`` [s]. Returns the inflow velocity,
    the bed pressure drop less the gas column's weight [Pa], the bed's gas fraction (from
    its mean particle height, 1 - N V_p / (2 A h_mean)) every 10 ms, and W/A [Pa]."""
    width, height = WIDTH / 4.0, 0.060
    dom = Domain((0.0, 0.0, 0.0), (width, height, DEPTH), (True, False, True))
    walls = [PlaneWall((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), name="distributor"),
             PlaneWall((0.0, height, 0.0), (0.0, -1.0, 0.0), name="top")]

    def build(coupled):
        return Simulation(dom, [Material("bead", DENSITY)], contact_model(),
                          gravity=(0.0, -GRAVITY, 0.0), walls=walls, tcoll_ratio=TCOLL_RATIO,
                          threads=threads, ordering="cell", fluid=coupled)
    dry = build(None)
    r = np.full(count, 0.5 * DIAMETER)
    dry.add_particles(random_fill((0.0, 0.0, 0.0), (width, 0.058, DEPTH), r,
                                  periodic=(True, False, True), seed=seed), r)
    dry.run(time=0.3)
    gas = FluidCoupling(cells=[4, 22, 4], density=GAS_DENSITY, viscosity=GAS_VISCOSITY,
                        drag="gidaspow", boundaries=[
                            {"face": "y-", "type": "inflow", "velocity": [0.0, U_FINAL, 0.0],
                             "ramp": [[0.0, 0.0], [ramp_time, U_FINAL]]},
                            {"face": "y+", "type": "outlet", "pressure": 0.0}])
    sim = build(gas)
    sim.add_particles(dry.state.x, r, velocities=dry.state.v)
    area = width * DEPTH
    vp = math.pi * DIAMETER ** 3 / 6.0
    out = {"u": [], "dp": [], "eps": []}
    while sim.time < ramp_time - landing_tolerance(ramp_time):
        sim.advance_to(min(ramp_time, sim.time + 0.01))
        out["u"].append(U_FINAL * sim.time / ramp_time)
        out["dp"].append(gas.bed_pressure_drop() - GAS_DENSITY * GRAVITY * height)
        out["eps"].append(1.0 - count * vp / (2.0 * area * float(sim.state.x[:, 1].mean())))
    wa = count * DENSITY * vp * GRAVITY / area
    return {k: np.array(v) for k, v in out.items()} | {"weight_per_area": wa}


def fluidization_point(data: dict) -> dict:
    """The plateau pressure drop (mean over U in [0.45, 0.6] m/s), U_mf where the fixed
    bed's fit dp = a U + b U^2 (U in [0.05, 0.25] m/s) reaches the plateau, and the bed's
    gas fraction there."""
    u, dp, eps = data["u"], data["dp"], data["eps"]
    plateau = float(np.mean(dp[(u >= 0.45) & (u <= 0.6)]))
    fixed = (u >= 0.05) & (u <= 0.25)
    a, b = np.linalg.lstsq(np.column_stack([u[fixed], u[fixed] ** 2]), dp[fixed],
                           rcond=None)[0]
    u_mf = float((-a + math.sqrt(a * a + 4.0 * b * plateau)) / (2.0 * b)) if b > 0 else \
        plateau / a
    eps_mf = float(np.interp(u_mf, u, eps))
    return {"plateau": plateau, "u_mf": u_mf, "eps_mf": eps_mf,
            "weight_per_area": data["weight_per_area"]}


def weight_per_area() -> float:
    """W/A [Pa] of the particles."""
    return COUNT * DENSITY * math.pi * DIAMETER ** 3 / 6.0 * GRAVITY / (WIDTH * DEPTH)


def evaluate(data: dict, perturb: float = 0.0) -> CaseResult:
    """Metrics of module docstring; ``perturb`` (the must-fail twin) scales the measured
    pressure drop by (1 + perturb) and moves every profile away from the data by perturb."""
    res = CaseResult("muller")
    mode, s = data["mode"], data["samples"]
    wa = weight_per_area()
    gas_column = GAS_DENSITY * GRAVITY * HEIGHT
    late = s["t"] >= 0.5 * mode["t_end"] - 1e-12
    dp = float(np.mean(s["dp"][late])) - gas_column
    ratio = dp / wa * (1.0 + perturb)
    lo, hi = PRESSURE_RANGE
    res.add("bed pressure drop dp / (W/A)", ratio, 0.5 * (lo + hi), 0.5 * (hi - lo), "-",
            note=f"W/A = {wa:.4g} Pa; gate [{lo}, {hi}]; MFIX-Exa regression 1.032")
    expansion = float(np.mean(s["mean_height"][late])) / data["bed"]["mean_height"]
    res.add("bed expansion: mean particle height / settled", expansion * (1.0 - perturb),
            EXPANSION_MIN + 1.0, 1.0, "-", note=f"floor {EXPANSION_MIN} (U > U_mf)")
    res.add("particles kept (count lost)", float(COUNT - data["particles"]), 0.0, 0.0,
            "particles")
    rate = data["u_final"] / (HEIGHT / CELLS[1])
    res.add("largest per-cell continuity residual of any fluid step / (U/h)",
            data["worst_residual"] / rate, 0.0, 1e-6, "-",
            note=f"U/h = {rate:.3g} 1/s; the pressure solve's relative tolerance is 1e-8")
    scale = max(abs(data["gross_in"]), 1e-30)
    res.add("gas volume balance |in - out - d(int eps dV)| / volume in", abs(
        data["volume_in"] - data["volume_change"]) / scale, 0.0, 1e-8, "-",
            note="the per-cell residuals of the pressure solve (above) bound it by 2e-7 H/h = "
                 "9e-6; a wrong face flux gives 1e-3 or more")
    if mode["t_end"] >= FULL["t_end"]:
        _profile_metrics(res, data, perturb)
    res.info.update(_info(data, dp, wa, expansion))
    return res


def _profiles(data, sums, n):
    bins = data["bins"]
    centres = 0.5 * (bins[1:] + bins[:-1])
    phi16, phi31 = sums[0] / n, sums[3] / n
    with np.errstate(invalid="ignore", divide="ignore"):
        vel = np.where(sums[7] > 0, sums[8] / sums[7], np.nan)
    return centres, 1.0 - phi16, 1.0 - phi31, vel


def muller_profiles() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Müller et al.'s measured profiles at U = 0.6 m/s (cases/data/muller_fluidized_bed):
    key -> (x from the left wall [m], value): void fraction at 16.4 and 31.2 mm, time-averaged
    vertical particle velocity [m/s] at 19.9 mm."""
    from .reference_data import muller_vertical_particle_velocity, muller_void_fraction
    out = {}
    for h in (16.4, 31.2):
        d = muller_void_fraction(h)
        out[f"void_{h}"] = (d["x_from_left_wall_m"], d["void_fraction"])
    v = muller_vertical_particle_velocity()
    out["velocity_19.9"] = (v["x_from_left_wall_m"],
                            v["time_avg_vertical_particle_velocity_m_per_s"])
    return out


def _profile_metrics(res: CaseResult, data: dict, perturb: float) -> None:
    ref = muller_profiles()
    centres, void16, void31, vel = _profiles(data, data["sums"], data["n_avg"])
    for label, void, key in (("16.4 mm", void16, "void_16.4"), ("31.2 mm", void31,
                                                                "void_31.2")):
        xr, yr = ref[key]
        sim_at = np.interp(xr, centres, void) + perturb
        rms = float(np.sqrt(np.mean((sim_at - yr) ** 2)))
        res.add(f"void fraction at {label}: RMS against Müller's MRI", rms, 0.0, 0.07, "-")
        centre = float(np.mean(void[(centres > 0.015) & (centres < 0.030)]))
        walls = float(np.mean(void[(centres < 0.006) | (centres > 0.038)]))
        floor = 0.03 if key == "void_16.4" else 0.10
        res.add(f"void fraction at {label}: centre - walls", centre - walls - perturb,
                floor + 1.0, 1.0, "-", note=f"floor {floor}")
    xr, yr = ref["velocity_19.9"]
    sim_at = np.interp(xr, centres, np.nan_to_num(vel)) + perturb
    rms = float(np.sqrt(np.mean((sim_at - yr) ** 2)))
    res.add("vertical particle velocity at 19.9 mm: RMS", rms, 0.0, 0.04, "m/s")
    centre = float(np.nanmean(vel[(centres > 0.018) & (centres < 0.026)]))
    walls = float(np.nanmean(vel[(centres < 0.006) | (centres > 0.038)]))
    res.add("vertical particle velocity at 19.9 mm: centre", centre - perturb, 0.04 + 1.0, 1.0,
            "m/s", note="floor +0.04 m/s")
    res.add("vertical particle velocity at 19.9 mm: walls", walls + perturb, -0.02 - 1.0, 1.0,
            "m/s", note="ceiling -0.02 m/s")
    void_gap, vel_gap = halves_gaps(data)
    res.add("void fraction: the two halves of the window", void_gap, 0.0, 0.02, "-")
    res.add("particle velocity: the two halves of the window", vel_gap, 0.0, 0.015, "m/s")
    res.curves.update({"x_m": centres.tolist(), "void_16.4": void16.tolist(),
                       "void_31.2": void31.tolist(), "velocity_19.9": vel.tolist()})


def _info(data, dp, wa, expansion) -> dict:
    s = data["samples"]
    return {"pressure_drop_pa": dp, "weight_per_area_pa": wa, "expansion": expansion,
            "settled_mean_height_m": data["bed"]["mean_height"],
            "settle_time_s": data["bed"]["settle_time"], "fluid_steps": data["fluid_steps"],
            "particle_steps": data["steps"], "u_final": data["u_final"],
            "filter_width_m": data["filter_width"], "t_end_s": data["mode"]["t_end"],
            "dp_series_pa": s["dp"].tolist(), "t_series_s": s["t"].tolist(),
            "mean_height_series_m": s["mean_height"].tolist()}


def run(quick: bool = True, perturb: float = 0.0, scheme: str = "euler",
        threads: int | None = None) -> CaseResult:
    """Validation case "muller" (:func:`measure` then :func:`evaluate`) with ``scheme``, one
    of :data:`FLUID_SCHEMES`."""
    return evaluate(measure(quick, threads, scheme=scheme), perturb)
