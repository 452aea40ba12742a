"""Loaders for the digitised reference data shipped in ``grainflow/cases/data/``.

The CSV files are unchanged copies of the workplace's ``shared/data/`` folders; each folder's
README.md names the original source (repository, file and paper). Every loader returns a dict
mapping the CSV column name to a float ``np.ndarray`` (one entry per row).
"""

from __future__ import annotations

import csv
import io
from importlib import resources

import numpy as np

OBLIQUE_IMPACT_FOLDER = "oblique_impact_kharaz"
FLUIDIZED_BED_FOLDER = "muller_fluidized_bed"


def load_csv(folder: str, filename: str) -> dict[str, np.ndarray]:
    """Read ``cases/data/<folder>/<filename>`` (header row + numeric rows) into columns.

    Returns {column name: 1-D float array}, columns in file order.
    """
    resource = resources.files("grainflow.cases").joinpath("data", folder, filename)
    text = resource.read_text(encoding="utf-8")
    rows = [row for row in csv.reader(io.StringIO(text)) if row]
    header, body = rows[0], rows[1:]
    values = np.array(body, dtype=float).reshape(len(body), len(header))
    return {name.strip(): values[:, i].copy() for i, name in enumerate(header)}


def oblique_mfix_lsd_reference() -> dict[str, np.ndarray]:
    """MFiX DEM05 linear spring-dashpot reference solution (oblique impact on a wall).

    Source: MFiX regression test DEM05 / DEM05-y, files AUTOTEST/POST_COEFF.dat, POST_OMEGA.dat,
    POST_ALPHA.dat, "LINEAR SPRING-DASHPOT, Part-Part" column (via github.com/rporcu/Microphysics).
    Set-up: d = 5 mm, rho = 4000 kg/m^3, |v| = 3.9 m/s, k_n = 1.72e7 N/m, k_t = 1.48e7 N/m,
    e = 1, mu = 0.092 (VALIDATION.md s.2).

    Columns: impact_angle_deg [deg from the normal], tangential_restitution [-] (v_t'/v_t of the
    centre), angular_velocity_rad_per_s [rad/s], rebound_angle_centre_deg [deg].
    """
    return load_csv(OBLIQUE_IMPACT_FOLDER, "mfix_DEM05_LSD_reference_solution.csv")


def oblique_mfix_lsd_particle_wall() -> dict[str, np.ndarray]:
    """MFiX DEM05 LSD particle-wall solution from MFiX's AUTOTEST files (0.5-65 deg).

    Source: tests/dem/DEM05/AUTOTEST/POST_{COEFF,OMEGA,ALPHA}.dat of MFiX (GitHub copy
    truongd8593/mfix), "Part-Wall" columns; see the folder README for how it differs from
    :func:`oblique_mfix_lsd_reference` below the critical angle.
    """
    return load_csv("oblique_impact_kharaz", "mfix_DEM05_LSD_particle_wall_autotest.csv")


def oblique_kharaz_experiment() -> dict[str, dict[str, np.ndarray]]:
    """Kharaz, Gorham & Salman (2001), Powder Technol. 120, 281-291: 5 mm alumina spheres at
    3.9 m/s on a glass anvil, as digitised in the MFiX DEM05 "Experiment" blocks.

    Returns {"tangential_restitution", "angular_velocity", "rebound_angle"}, each a column dict.
    The first column of each is impact_angle_from_normal_deg [deg]; the second is respectively
    v_t'/v_t [-], |omega'| [rad/s] and the rebound angle of the centre velocity [deg].
    """
    files = {
        "tangential_restitution": "kharaz2001_exp_tangential_restitution_MFIX_digitization.csv",
        "angular_velocity": "kharaz2001_exp_angular_velocity_MFIX_digitization.csv",
        "rebound_angle": "kharaz2001_exp_rebound_angle_centre_MFIX_digitization.csv",
    }
    return {key: load_csv(OBLIQUE_IMPACT_FOLDER, name) for key, name in files.items()}


def muller_void_fraction(height_mm: float, source: str = "exp") -> dict[str, np.ndarray]:
    """Müller et al. (Powder Technol. 184 (2008) 241; Particuology 7 (2009) 297) pseudo-2D bed at
    U = 0.6 m/s: void-fraction traverse at 16.4 or 31.2 mm above the distributor.

    source: "exp" (MRI experiment) or "sim" (presumed Müller DEM result; secondary). Digitised
    files from github.com/xiaoh/sediFoam, cases/auto-testing/test-cases/expMueller06/.
    Columns: x_from_left_wall_m [m], void_fraction [-] (gas volume fraction).
    """
    heights = {16.4: "h16.4mm", 31.2: "h31.2mm"}
    suffixes = {"exp": "exp", "sim": "sim_presumed_Muller_DEM"}
    if height_mm not in heights or source not in suffixes:
        raise ValueError(f"no void-fraction data for height {height_mm} mm, source {source!r}")
    name = f"U0.6_voidfraction_{heights[height_mm]}_{suffixes[source]}.csv"
    return load_csv(FLUIDIZED_BED_FOLDER, name)


def muller_vertical_particle_velocity() -> dict[str, np.ndarray]:
    """Müller et al. bed at U = 0.6 m/s: time-averaged vertical particle velocity at ~20 mm
    (SediFoam samples at 19.9 mm), from github.com/xiaoh/sediFoam expMueller06 velocity06_200_s.csv.

    Columns: x_from_centre_m [m], x_from_left_wall_m [m] (= x + 0.022, derived),
    time_avg_vertical_particle_velocity_m_per_s [m/s, positive upward].
    """
    return load_csv(FLUIDIZED_BED_FOLDER, "U0.6_vertical_particle_velocity_h19.9mm.csv")
