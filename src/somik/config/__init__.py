"""The one somik configuration: frozen dataclasses, read from and written to TOML.

The CLI (through tyro) and the GUI both read and write this configuration. Every section checks
its own values in ``__post_init__``, so an invalid configuration cannot exist: constructing one
raises :class:`~somik.errors.ConfigError` with a one-line message naming the field, the bad value
and what is valid. Per-joint values (gains, motor constants) are tuples holding either one value
for every joint or one value per joint; their length is checked against the chain where they are
used (:func:`per_joint`). The gains and the gear ratios may also be left to the arm
(:data:`DERIVED`, an empty array): the paper's for the bundled arm, derived from the URDF's
inertials and limits for any other (:func:`somik.tracking.resolve_drive`).

TOML layout (every key optional; a missing key takes its default, an unknown key is an error that
names it and lists the valid keys)::

    [robot]      urdf, name, tool_frame, package_path
    [path]       start, end, phi_start_deg, phi_end_deg, rpy_start_deg, rpy_end_deg
    [learning]   rows, cols, iterations, seed, sampling, cycle_samples, distance,
                 neighbourhood, neighbourhood_n, realisation, damping, orient,
                 orientation_weight_m_per_rad
    [[learning.schedule]]  until, N, alpha   (one table per phase; the old key radius is read too)
    [readout]    method, samples, refine_steps, refine_damping, reach_tolerance_m,
                 continuity_m_per_rad, lookup_angles
    [tracking]   controller, duration_s, rate_hz, substeps, settle_s, settle_tolerance_m, kp, kd,
                 bandwidth_hz, damping_ratio, profile, ramp_fraction, waypoint_timing, reference,
                 gravity_compensation, velocity_feedforward, rate_gain_margin
    [motors]     gear_ratio, torque_constant, back_emf_constant, resistance, rotor_inertia,
                 viscous_friction, coulomb_friction, coulomb_velocity, supply_voltage

The package's modules: :mod:`~somik.config.checks` (the value checks, per-joint values),
:mod:`~somik.config.sections` (the dataclasses), :mod:`~somik.config.toml` (TOML read and
written), :mod:`~somik.config.files` (the files a user names, read and written),
:mod:`~somik.config.fields` (the fields' own docstrings) and
:mod:`~somik.config.serve` (the server's options). Every public name is exported here.
"""

from somik.config.checks import (
    DERIVED,
    PAPER_DRIVE,
    check_derivable,
    check_per_joint,
    finite_number,
    integer_in,
    is_derived,
    one_of,
    per_joint,
)
from somik.config.fields import field_docs
from somik.config.files import (
    MAX_NAME_BYTES,
    MAX_PATH_BYTES,
    check_output,
    check_outputs,
    check_path_name,
    decode_text,
    read_user_file,
    write_output,
)
from somik.config.sections import (
    BOOL_CHOICES,
    MAX_COORDINATE_M,
    MAX_ITERATIONS,
    MAX_NEURONS,
    MAX_RADIUS,
    READOUT_METHODS,
    TABLE_1,
    ControllerName,
    InitialAngles,
    LatticeDistance,
    LearningConfig,
    MotorConfig,
    NeighbourhoodReading,
    Orient,
    PathConfig,
    Phase,
    ReadoutConfig,
    ReadoutMethod,
    Realisation,
    RegionShape,
    RobotConfig,
    Sampling,
    SomikConfig,
    TrackingConfig,
    WaypointTiming,
    check_schedule,
)
from somik.config.serve import (
    ServeConfig,
    usable_cores,
)
from somik.config.toml import (
    MAX_CONFIG_BYTES,
    MAX_TOML_DEPTH,
    config_from_dict,
    dumps_config,
    load_config,
    loads_config,
    parse_toml,
    renamed_keys,
    save_config,
    toml_depth,
    toml_key,
)
from somik.errors import ConfigError

__all__ = [
    "BOOL_CHOICES",
    "DERIVED",
    "MAX_CONFIG_BYTES",
    "MAX_COORDINATE_M",
    "MAX_ITERATIONS",
    "MAX_NAME_BYTES",
    "MAX_NEURONS",
    "MAX_PATH_BYTES",
    "MAX_RADIUS",
    "MAX_TOML_DEPTH",
    "PAPER_DRIVE",
    "READOUT_METHODS",
    "TABLE_1",
    "ConfigError",
    "ControllerName",
    "InitialAngles",
    "LatticeDistance",
    "LearningConfig",
    "MotorConfig",
    "NeighbourhoodReading",
    "Orient",
    "PathConfig",
    "Phase",
    "ReadoutConfig",
    "ReadoutMethod",
    "Realisation",
    "RegionShape",
    "RobotConfig",
    "Sampling",
    "ServeConfig",
    "SomikConfig",
    "TrackingConfig",
    "WaypointTiming",
    "check_derivable",
    "check_output",
    "check_outputs",
    "check_path_name",
    "check_per_joint",
    "check_schedule",
    "config_from_dict",
    "decode_text",
    "dumps_config",
    "field_docs",
    "finite_number",
    "integer_in",
    "is_derived",
    "load_config",
    "loads_config",
    "one_of",
    "parse_toml",
    "per_joint",
    "read_user_file",
    "renamed_keys",
    "save_config",
    "toml_depth",
    "toml_key",
    "usable_cores",
    "write_output",
]
