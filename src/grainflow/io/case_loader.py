"""Reading a case file into a :class:`~grainflow.io.case_schema.Case`, and building the run.

:func:`load_case` parses TOML (:mod:`tomllib`) and validates it against the schema; every
problem becomes one line of a :class:`CaseError` of the form
``FILE: key.path: what was expected, got what was given`` followed by a hint (the key's
description), e.g. ``case.toml: contacts.particle_particle.restitution: must be in (0, 1],
got 1.3``. Unknown keys get a "did you mean" suggestion; TOML syntax errors name the line.

:func:`build_simulation` constructs the :class:`~grainflow.simulation.Simulation` and adds the
particles of every source. Legal but physically dangerous inputs raise a
:class:`GrainflowWarning` (Python :mod:`warnings`): dt above t_c / 10, a skin below 5 % of the
smallest diameter, overlapping initial particles (particle-particle or particle-wall).
"""

from __future__ import annotations

import difflib
import math
import re
import tomllib
import types
import typing
import warnings
from importlib import resources
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ValidationError

from .case_schema import AXES, Case, FileSource, LatticeSource, RandomSource

BUILTIN_CASES = ("settling_bed",)
"""Names of the cases shipped in grainflow/cases/builtin/ (NAME.toml)."""

MAX_LISTED_ERRORS = 20


class CaseError(ValueError):
    """A case file that cannot be used. ``issues`` holds one human message per problem."""

    def __init__(self, issues: list[str]):
        self.issues = list(issues)
        super().__init__("\n".join(self.issues))


class GrainflowWarning(UserWarning):
    """A legal but physically dangerous input (the run may be wrong, unstable or slow)."""


# -- loading --------------------------------------------------------------------------------------
def load_case(path) -> Case:
    """Read and validate the TOML case file ``path``; raises :class:`CaseError`."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CaseError([f"{p}: case file not found"]) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CaseError([f"{p}: cannot read the case file ({exc})"]) from None
    return load_case_text(text, name=str(p), base_dir=p.resolve().parent)


def load_builtin_case(name: str = "settling_bed") -> Case:
    """One of the cases shipped with grainflow (:data:`BUILTIN_CASES`), no file needed."""
    if name not in BUILTIN_CASES:
        raise CaseError([f"builtin case '{name}' does not exist (known: "
                         f"{', '.join(BUILTIN_CASES)})"])
    res = resources.files("grainflow.cases").joinpath("builtin", f"{name}.toml")
    return load_case_text(res.read_text(encoding="utf-8"), name=f"<builtin:{name}>",
                          base_dir=None)


def load_case_text(text: str, name: str = "<case>", base_dir=None) -> Case:
    """Validate TOML ``text``; ``name`` prefixes the messages, relative file paths are taken
    from ``base_dir`` (default: the working directory). Raises :class:`CaseError`."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CaseError([_toml_message(name, text, exc)]) from None
    context = {"base_dir": None if base_dir is None else str(base_dir)}
    try:
        case = Case.model_validate(data, context=context)
    except ValidationError as exc:
        raise CaseError(format_validation_error(exc, name)) from None
    case._source_path = None if name.startswith("<") else name
    case._source_text = text
    return case


def _toml_message(name: str, text: str, exc: tomllib.TOMLDecodeError) -> str:
    msg = str(exc)
    m = re.search(r"\(at line (\d+), column (\d+)\)", msg)
    if m is None:
        m2 = re.search(r"\(at end of document\)", msg)
        where = "end of file" if m2 else "?"
        what = re.sub(r" \(at .*\)$", "", msg)
        return f"{name}: TOML syntax error at {where}: {what}"
    line, col = int(m.group(1)), int(m.group(2))
    what = msg[:m.start()].strip()
    lines = text.splitlines()
    src = lines[line - 1] if 0 < line <= len(lines) else ""
    return (f"{name}: line {line}, column {col}: TOML syntax error: {what}\n"
            f"    {src}\n    {' ' * (col - 1)}^")


# -- error messages ------------------------------------------------------------------------------
def _unwrap(tp):
    """Strip Annotated and Optional from a type annotation."""
    while True:
        origin = typing.get_origin(tp)
        if origin is typing.Annotated:
            tp = typing.get_args(tp)[0]
        elif origin in (typing.Union, types.UnionType):
            args = [a for a in typing.get_args(tp) if a is not type(None)]
            if len(args) == 1:
                tp = args[0]
            else:
                return tp
        else:
            return tp


def _is_model(tp) -> bool:
    return isinstance(tp, type) and issubclass(tp, BaseModel)


def _union_member(tp, tag: str):
    for member in typing.get_args(tp):
        member = _unwrap(member)
        if _is_model(member):
            for key in ("kind", "type"):
                f = member.model_fields.get(key)
                if f is not None and tag in typing.get_args(f.annotation):
                    return member
    return None


def _walk(loc: tuple):
    """Follow ``loc`` through the schema: (display path, FieldInfo of the last key or None,
    the model class that holds the last key or None)."""
    tp = Case
    parts: list[str] = []
    field = None
    holder = None
    for elem in loc:
        tp = _unwrap(tp) if tp is not None else None
        origin = typing.get_origin(tp) if tp is not None else None
        if isinstance(elem, int):
            parts.append(f"[{elem}]")
            tp = typing.get_args(tp)[0] if origin is list else None
            continue
        if tp is not None and origin in (typing.Union,) and _union_member(tp, elem) is not None:
            tp = _union_member(tp, elem)        # discriminator tag: not part of the user's path
            continue
        parts.append(("." if parts else "") + str(elem))
        if _is_model(tp):
            holder = tp
            field = tp.model_fields.get(elem)
            tp = field.annotation if field is not None else None
        elif origin is dict:
            holder, field = None, None
            tp = typing.get_args(tp)[1]
        else:
            holder, field, tp = None, None, None
    return "".join(parts), field, holder, tp


_TOML_TYPES = {bool: "a boolean", int: "an integer", float: "a float", str: "a string",
               list: "an array", dict: "a table"}


def _given(value) -> str:
    kind = next((v for k, v in _TOML_TYPES.items() if type(value) is k), type(value).__name__)
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    if isinstance(value, bool):
        text = "true" if value else "false"
    return f"{text} ({kind})"


def _unit(description: str | None) -> str:
    m = re.search(r"\[([^\]]+)\]", description or "")
    return f" {m.group(1)}" if m and m.group(1) != "-" else ""


def _hint(field) -> str:
    return f"\n    hint: {field.description}" if field is not None and field.description else ""


def _suggest(value, options) -> str:
    """'; did you mean 'x'?' for the closest option (difflib, or a prefix match), else ''."""
    text = str(value)
    close = difflib.get_close_matches(text, list(options), n=1, cutoff=0.6)
    if not close:
        close = [o for o in options if text and (o.startswith(text) or text.startswith(o))][:1]
    return f"; did you mean '{close[0]}'?" if close else ""


def _message(err: dict) -> tuple[tuple, str]:
    """(location, message) of one pydantic error."""
    loc = tuple(err["loc"])
    kind = err["type"]
    ctx = err.get("ctx") or {}
    value = err.get("input")
    if kind == "case_check":
        return loc + tuple(ctx["path"]), ctx["message"]
    if kind == "missing":
        return loc, "is required but missing"
    if kind == "extra_forbidden":
        _, _, holder, _ = _walk(loc)
        allowed = list(holder.model_fields) if holder is not None else []
        sugg = _suggest(loc[-1], allowed)
        if sugg:
            return loc, f"unknown key{sugg}"
        return loc, f"unknown key (allowed here: {', '.join(allowed)})"
    if kind == "union_tag_invalid":
        key = ctx.get("discriminator", "'kind'").strip("'")
        options = re.findall(r"'([^']*)'", ctx.get("expected_tags", ""))
        return loc + (key,), (f"must be one of {', '.join(repr(o) for o in options)}, got "
                              f"'{ctx.get('tag')}'{_suggest(ctx.get('tag'), options)}")
    if kind == "union_tag_not_found":
        key = ctx.get("discriminator", "'kind'").strip("'")
        return loc + (key,), "is required but missing (it selects the kind of entry)"
    if kind == "literal_error":
        options = re.findall(r"'([^']*)'", ctx.get("expected", ""))
        return loc, (f"must be one of {', '.join(repr(o) for o in options)}, got "
                     f"{_given(value)}{_suggest(value, options)}")
    _, field, _, _ = _walk(loc)
    unit = _unit(field.description if field is not None else None)
    bounds = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<",
              "less_than_equal": "<="}
    if kind in bounds:
        limit = next(iter(ctx.values()))
        limit = f"{limit:g}" if isinstance(limit, (int, float)) else limit
        return loc, f"must be {bounds[kind]} {limit}{unit}, got {value!r}"
    if kind in ("float_type", "float_parsing"):
        return loc, f"expected a number{unit and ' [' + unit.strip() + ']'}, got {_given(value)}"
    if kind in ("int_type", "int_parsing", "int_from_float"):
        return loc, f"expected an integer, got {_given(value)}"
    if kind in ("bool_type", "bool_parsing"):
        return loc, f"expected true or false, got {_given(value)}"
    if kind in ("string_type",):
        return loc, f"expected a string, got {_given(value)}"
    if kind in ("list_type", "tuple_type"):
        return loc, f"expected an array, got {_given(value)}"
    if kind in ("model_type", "dict_type", "model_attributes_type"):
        return loc, f"expected a table, got {_given(value)}"
    if kind == "finite_number":
        return loc, f"must be a finite number, got {value!r}"
    if kind in ("too_short", "too_long"):
        lo = ctx.get("min_length")
        hi = ctx.get("max_length")
        _, field, _, _ = _walk(loc)
        meta = {k: getattr(m, k) for m in (field.metadata if field is not None else [])
                for k in ("min_length", "max_length") if getattr(m, k, None) is not None}
        lo = meta.get("min_length", lo)
        hi = meta.get("max_length", hi)
        if lo is not None and lo == hi:
            want = f"exactly {lo}"
        elif kind == "too_short":
            want = f"at least {lo}"
        else:
            want = f"at most {hi}"
        return loc, f"expected {want} entries, got {ctx.get('actual_length')}"
    if kind == "value_error":
        msg = err["msg"]
        return loc, msg[len("Value error, "):] if msg.startswith("Value error, ") else msg
    return loc, f"{err['msg']}, got {_given(value)}"


def format_validation_error(exc: ValidationError, name: str) -> list[str]:
    """One ``NAME: key.path: message`` line (plus a hint line) per error of ``exc``."""
    out = []
    errors = exc.errors()
    for err in errors[:MAX_LISTED_ERRORS]:
        loc, msg = _message(err)
        path, field, _, _ = _walk(loc)
        hint = "" if err["type"] in ("extra_forbidden",) else _hint(field)
        out.append(f"{name}: {path or '(top level)'}: {msg}{hint}")
    if len(errors) > MAX_LISTED_ERRORS:
        out.append(f"{name}: ... and {len(errors) - MAX_LISTED_ERRORS} more problems")
    return out


# -- building -----------------------------------------------------------------------------------
def _pair_params(model: str, params: dict):
    from ..materials import HertzMindlin, LinearSpringDashpot
    if model == "lsd":
        return LinearSpringDashpot(k_n=params["k_n"], restitution=params["restitution"],
                                   friction=params["friction"], k_t_ratio=params["k_t_ratio"],
                                   eta_t_ratio=params["eta_t_ratio"],
                                   rolling_friction=params["rolling_friction"])
    return HertzMindlin(restitution=params["restitution"], friction=params["friction"],
                        rolling_friction=params["rolling_friction"])


def _contact_model(case: Case, materials: list):
    from ..materials import ContactModel
    c = case.contacts
    pp = c.particle_particle.model_dump()
    pw = (c.particle_wall or c.particle_particle).model_dump()

    def merged(base: dict, override) -> dict:
        return {**base, **override.model_dump(exclude_unset=True, exclude={"materials"})}

    pairs = {tuple(p.materials): _pair_params(c.model, merged(pp, p)) for p in c.pairs}
    walls = {tuple(p.materials): _pair_params(c.model, merged(pw, p)) for p in c.wall_pairs}
    used = {w.material for w in case.walls}
    if case.box_walls is not None:
        used.add(case.box_walls.material)
    used |= {p.materials[1] for p in c.wall_pairs}
    wall_materials = [m for m in materials if m.name in used]
    return ContactModel(_pair_params(c.model, pp), _pair_params(c.model, pw), pairs, walls,
                        wall_materials)


def _walls(case: Case):
    from ..geometry.mesh import MeshWall
    from ..geometry.walls import PlaneWall, RevolvedWall, box_walls
    walls = []
    for k, w in enumerate(case.walls):
        kw = dict(material=w.material, velocity=tuple(w.velocity), name=f"walls[{k}]",
                  motion_start=w.motion_start)
        if w.type == "plane":
            walls.append(PlaneWall(tuple(w.point), tuple(w.normal), **kw))
        elif w.type == "cylinder":
            walls.append(RevolvedWall.cylinder(tuple(w.base), tuple(w.axis), w.radius, w.length,
                                               **kw))
        elif w.type == "cone":
            walls.append(RevolvedWall.cone(tuple(w.base), tuple(w.axis), w.radius_base,
                                           w.radius_top, w.length, **kw))
        elif w.type == "disk":
            walls.append(RevolvedWall.disk(tuple(w.center), tuple(w.normal), w.radius,
                                           w.hole_radius, **kw))
        else:
            try:
                walls.append(MeshWall.from_stl(w.path, scale=w.scale, **kw))
            except ValueError as exc:
                raise CaseError([f"{case.source_path or '<case>'}: walls[{k}].path: {exc}"]) \
                    from None
    if case.box_walls is not None:
        axes = case.box_walls.axes
        if axes is None:
            idx = [a for a in range(3) if not case.domain.periodic[a]]
        else:
            idx = [AXES.index(a) for a in axes]
        walls += box_walls(case.domain.lo, case.domain.hi, idx, case.box_walls.material)
    return walls


def _cylinder_region(spec):
    from ..geometry.regions import CylinderRegion
    return CylinderRegion(tuple(spec.base), tuple(spec.axis), spec.radius, spec.length)


def _inlets_and_outlets(sim, case: Case) -> None:
    from ..geometry.outlets import Outlet
    from ..geometry.regions import BoxRegion
    from ..geometry.sources import PourSource
    for k, s in enumerate(case.inlets):
        region = (BoxRegion(tuple(s.region.lo), tuple(s.region.hi)) if s.region is not None
                  else _cylinder_region(s.cylinder))
        PourSource(s.name, region, s.rate, radius=s.radius, radius_min=s.radius_min,
                   radius_max=s.radius_max, material=s.material, velocity=tuple(s.velocity),
                   start=s.start, stop=s.stop, count=s.count, interval=s.interval,
                   seed=s.seed).attach(sim)
    for o in case.outlets:
        region = None if o.region is None else BoxRegion(tuple(o.region.lo), tuple(o.region.hi))
        Outlet(o.name, point=o.point, normal=o.normal, region=region).attach(sim)


def _region(src, case: Case):
    r = getattr(src, "region", None)
    return (np.array(case.domain.lo if r is None else r.lo, float),
            np.array(case.domain.hi if r is None else r.hi, float))


def _read_particle_file(path: str, where: str) -> np.ndarray:
    try:
        if path.lower().endswith(".npy"):
            data = np.load(path, allow_pickle=False)
        else:
            with open(path, encoding="utf-8") as fh:
                first = fh.readline()
            try:
                [float(v) for v in first.split(",") if v.strip()]
                skip = 0
            except ValueError:
                skip = 1
            data = np.loadtxt(path, delimiter=",", skiprows=skip, ndmin=2)
    except (OSError, ValueError) as exc:
        raise CaseError([f"{where}: cannot read '{path}': {exc}"]) from None
    data = np.asarray(data, dtype=float)
    if data.ndim != 2 or data.shape[1] not in (4, 7) or data.shape[0] == 0:
        raise CaseError([f"{where}: '{path}' must have rows of x, y, z, radius [m] "
                         f"(optionally vx, vy, vz [m/s]), got an array of shape {data.shape}"])
    if not np.all(np.isfinite(data)):
        raise CaseError([f"{where}: '{path}' holds non-finite values"])
    if np.any(data[:, 3] <= 0):
        k = int(np.argmax(data[:, 3] <= 0))
        raise CaseError([f"{where}: '{path}' row {k}: radius must be > 0 m, got {data[k, 3]!r}"])
    return data


def source_particles(src, case: Case, where: str, density: float):
    """Positions [m] (n, 3), radii [m] (n,) and velocities [m/s] (n, 3) of one source."""
    lo, hi = _region(src, case)
    v_file = None
    if isinstance(src, LatticeSource):
        from ..geometry.regions import BoxRegion, lattice_in_region
        x = lattice_in_region(BoxRegion(tuple(lo), tuple(hi)), src.radius,
                              solid_fraction=src.solid_fraction, spacing=src.spacing)
        if src.cylinder is not None:
            x = x[_cylinder_region(src.cylinder).contains(x, src.radius)]
        r = np.full(x.shape[0], src.radius)
        if x.shape[0] == 0:
            raise CaseError([f"{where}: the lattice region {lo.tolist()} .. {hi.tolist()} m "
                             f"{'and cylinder ' if src.cylinder is not None else ''}"
                             f"holds no sphere of radius {src.radius} m"])
    elif isinstance(src, RandomSource):
        from ..geometry.fill import random_fill
        rng = np.random.default_rng(src.seed)
        if src.radius is not None:
            mean_r3 = src.radius ** 3
        else:
            a, b = src.radius_min, src.radius_max
            mean_r3 = (b ** 4 - a ** 4) / (4 * (b - a)) if b > a else a ** 3
        if src.count is not None:
            n = src.count
        else:
            n = int(round(src.solid_fraction * float(np.prod(hi - lo))
                          / (4.0 / 3.0 * math.pi * mean_r3)))
            if n < 1:
                raise CaseError([f"{where}.solid_fraction: {src.solid_fraction} of the region "
                                 f"is less than one particle"])
        r = (np.full(n, src.radius) if src.radius is not None
             else rng.uniform(src.radius_min, src.radius_max, n))
        full = [bool(case.domain.periodic[a] and lo[a] == case.domain.lo[a]
                     and hi[a] == case.domain.hi[a]) for a in range(3)]
        try:
            x = random_fill(lo, hi, r, periodic=full, seed=src.seed)
        except ValueError as exc:
            raise CaseError([f"{where}: {exc}"]) from None
    elif isinstance(src, FileSource):
        data = _read_particle_file(src.path, where)
        x, r = data[:, :3].copy(), data[:, 3].copy()
        if data.shape[1] == 7:
            if "velocity" in src.model_fields_set or src.velocity_rms is not None:
                raise CaseError([f"{where}: '{src.path}' has velocity columns; do not also "
                                 f"give velocity or velocity_rms"])
            v_file = data[:, 4:7].copy()
        dlo, dhi = np.asarray(case.domain.lo), np.asarray(case.domain.hi)
        per = np.asarray(case.domain.periodic)
        outside = np.any(((x < dlo) | (x > dhi)) & ~per, axis=1)
        if np.any(outside):
            k = int(np.argmax(outside))
            raise CaseError([f"{where}: '{src.path}' row {k}: centre {x[k].tolist()} m lies "
                             f"outside the domain {case.domain.lo} .. {case.domain.hi} m"])
    else:  # pragma: no cover - the schema admits no other kind
        raise TypeError(type(src))
    if v_file is not None:
        v = v_file
    else:
        v = np.tile(np.asarray(src.velocity, float), (x.shape[0], 1))
        if src.velocity_rms is not None and src.velocity_rms > 0:
            from ..geometry.fill import gaussian_velocities
            v += gaussian_velocities(x.shape[0], src.velocity_rms, src.velocity_seed,
                                     masses=density * r ** 3)
    return x, r, v


def build_simulation(case: Case, threads: int | None = None, particles: bool = True):
    """The :class:`~grainflow.simulation.Simulation` of ``case`` with its particles added
    (``particles=False``: none, e.g. before restoring a checkpoint). ``threads`` overrides the
    case's. Issues :class:`GrainflowWarning` for dangerous inputs; raises :class:`CaseError`
    when a source cannot produce its particles."""
    from ..geometry.domain import Domain
    from ..materials import Material
    from ..simulation import Simulation

    name = case.source_path or "<case>"
    d = case.domain
    domain = Domain(tuple(d.lo), tuple(d.hi), tuple(d.periodic))
    materials = [Material(n, m.density, m.youngs_modulus, m.poisson_ratio)
                 for n, m in case.materials.items()]
    t = case.time
    from ..ordering import ReorderPolicy
    ordering = (None if case.ordering.method == "none"
                else ReorderPolicy(case.ordering.method, every_rebuilds=case.ordering.every))
    fluid = None
    if case.fluid is not None:
        from ..fluid.coupling import FluidCoupling
        fluid = FluidCoupling(**case.fluid.coupling_arguments())
    try:
        sim = Simulation(domain, materials, _contact_model(case, materials),
                         tuple(case.gravity), _walls(case), skin=t.skin, dt=t.dt,
                         tcoll_ratio=t.tcoll_ratio,
                         threads=threads if threads is not None else case.threads,
                         impact_speed=case.contacts.impact_speed, ordering=ordering,
                         fluid=fluid)
    except ValueError as exc:
        if fluid is None:
            raise
        raise CaseError([f"{name}: {exc}"]) from None
    if t.scheme == "adaptive":
        from ..integrators.adaptive import DEFAULT_TOLERANCE, AdaptiveIntegrator
        # with a gas the start force is recomputed each step (the coupling books each
        # accepted step's impulse from it: fluid/coupling.FluidCoupling.book_step)
        sim.integrator = AdaptiveIntegrator(tol=t.tolerance or DEFAULT_TOLERANCE,
                                        norm=t.norm or "absolute", dt_min=t.dt_min,
                                        dt_max=t.dt_max, reuse_force=case.fluid is None)
    elif t.scheme in ("euler-free", "multirate"):
        if case.fluid is not None and t.scheme == "euler-free":
            raise CaseError([f"{name}: time.scheme: 'euler-free' does not take a [fluid] "
                             f"(its free-flight steps predict contact onsets under gravity "
                             f"alone); use 'euler', 'multirate' or 'adaptive'"])
        if t.scheme == "euler-free":
            from ..integrators.free_flight import EulerFreeIntegrator
            sim.integrator = EulerFreeIntegrator()
        else:
            from ..integrators.multirate import DEFAULT_SUBSTEPS, MultirateIntegrator
            try:
                sim.integrator = MultirateIntegrator(substeps=t.substeps or DEFAULT_SUBSTEPS)
            except ValueError as exc:
                raise CaseError([f"{name}: time.scheme: {exc}"]) from None
    _inlets_and_outlets(sim, case)
    if not particles:
        return sim
    for k, src in enumerate(case.particles):
        mat = src.material or materials[0].name
        x, r, v = source_particles(src, case, f"{name}: particles[{k}]",
                                   case.materials[mat].density)
        sim.add_particles(x, r, mat, velocities=v)
    if sim.fluid is not None:
        why = sim.fluid.resolution_problem(sim.state.radius)
        if why is not None:
            raise CaseError([f"{name}: {why}"])
    for msg in physics_warnings(sim, case):
        warnings.warn(msg, GrainflowWarning, stacklevel=2)
    return sim


# -- warnings ---------------------------------------------------------------------------------
def physics_warnings(sim, case: Case | None = None) -> list[str]:
    """Messages for legal but dangerous set-ups of ``sim`` (with particles)."""
    out: list[str] = []
    st = sim.state
    if st.n == 0:
        return out
    times = sim.collision_times()
    if times:
        pair, tc = min(times.items(), key=lambda kv: kv[1])
        dt = sim.dt
        if dt > tc / 10:
            src = ("time.dt" if sim.fixed_dt is not None
                   else f"time.tcoll_ratio = {sim.tcoll_ratio:g} gives dt")
            out.append(f"{src} = {dt:.3g} s, {dt / tc:.3g} x the shortest collision time t_c = "
                       f"{tc:.3g} s ({pair}); above t_c / 10 contacts are under-resolved and "
                       f"the run may blow up (use dt <= {tc / 10:.3g} s or tcoll_ratio >= 10)")
    dmin = 2.0 * float(st.radius.min())
    if sim.user_skin is not None and sim.user_skin < 0.05 * dmin:
        out.append(f"time.skin = {sim.user_skin:.3g} m is below 5 % of the smallest diameter "
                   f"{dmin:.3g} m: the neighbour list is rebuilt almost every step (slow); "
                   f"0.1 x the largest diameter is a good start")
    out += overlap_warnings(sim)
    return out


def overlap_warnings(sim) -> list[str]:
    """Messages for initial particle-particle and particle-wall overlaps (cKDTree search)."""
    from scipy.spatial import cKDTree
    st = sim.state
    out = []
    x = np.array(st.x[: st.n], dtype=float)
    r = st.radius[: st.n]
    lo, L = sim.domain.lo_array, sim.domain.length
    per = sim.domain.periodic_array
    y = x - lo
    box = np.where(per, L, 4.0 * (L + 4.0 * r.max()))
    y = np.where(per, np.mod(y, L), y + 2.0 * (L + 4.0 * r.max()) - 0.5 * L)
    y = np.minimum(y, np.nextafter(box, 0))
    tree = cKDTree(y, boxsize=box)
    pairs = tree.query_pairs(2.0 * float(r.max()), output_type="ndarray")
    if pairs.size:
        d = y[pairs[:, 1]] - y[pairs[:, 0]]
        d -= box * np.round(d / box)
        dist = np.sqrt((d * d).sum(1))
        ov = (r[pairs[:, 0]] + r[pairs[:, 1]] - dist) / (2 * np.minimum(r[pairs[:, 0]],
                                                                          r[pairs[:, 1]]))
        bad = ov > 1e-9
        if np.any(bad):
            k = int(np.argmax(ov))
            out.append(f"{int(bad.sum())} pairs of initial particles overlap (largest overlap "
                       f"{100 * ov[k]:.3g} % of a diameter, particle ids {int(st.id[pairs[k, 0]])}"
                       f" and {int(st.id[pairs[k, 1]])}); their first contact forces may launch "
                       f"them (space the sources apart, or use kind = 'random')")
    for w in sim.walls:
        ov = w.overlap(x, r) / (2 * r)
        bad = ov > 1e-9
        if np.any(bad):
            k = int(np.argmax(ov))
            out.append(f"{int(bad.sum())} initial particles overlap wall '{w.name}' (largest "
                       f"overlap {100 * ov[k]:.3g} % of a diameter, particle id "
                       f"{int(st.id[k])})")
    return out
