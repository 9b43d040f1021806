"""Serial chains read from a URDF: batched forward kinematics, Jacobians and the planar view.

Three parts, each its own module, all names exported here:

- :mod:`somik.robot.urdf`: :func:`load_urdf_model` loads a URDF safely (size limit, no XML
  entities, meshes resolved as ROS resolves them and only inside the package root they resolve
  against: :func:`resolve_mesh`).
- :mod:`somik.robot.chain`: :func:`load_chain` reads the serial chain from the root link to a
  tool frame into a :class:`Chain`: the actuated (revolute and continuous) joints with their
  axes, fixed origins (fixed joints folded in), limits and the inertia of the rigid body each
  joint moves. :class:`Chain` computes forward kinematics and the geometric Jacobian of the
  tool point for a whole batch of configurations at once (numba kernels, a few microseconds for
  one configuration).
- :mod:`somik.robot.planar`: :func:`planar_view` recognises the paper's arm type on any arm (a
  waist about the vertical, then joints about one horizontal axis, then joints held still; any
  zero pose) and gives its arm-plane coordinates, eq. (8) of the paper; :func:`paper_arm` is the
  one rule for when the paper's algorithm applies.

Conventions: the world frame is the URDF's root link (z up for the bundled arm); lengths in
metres, angles in radians; transforms ``T_a_b`` map coordinates in frame b to frame a.
"""

from somik.errors import interrupts_deferred

with interrupts_deferred():  # trimesh catches every exception while it imports, Ctrl-C too
    import trimesh  # noqa: F401 (imported here, first, so that a Ctrl-C is not swallowed)

from somik.robot.chain import (
    DEFAULT_TOOL_FRAME,
    SUPPORTED_JOINT_TYPES,
    Chain,
    chain_from_model,
    end_links,
    home_pose,
    load_chain,
    position_ik,
)
from somik.robot.planar import PlanarArm, paper_arm, planar_view
from somik.robot.urdf import (
    MAX_MESH_BYTES,
    MAX_PACKAGE_XML_BYTES,
    MAX_URDF_BYTES,
    URDF_JOINT_TYPES,
    MeshWarning,
    load_urdf_model,
    package_name,
    package_roots,
    resolve_mesh,
)

__all__ = [
    "DEFAULT_TOOL_FRAME", "MAX_MESH_BYTES", "MAX_PACKAGE_XML_BYTES", "MAX_URDF_BYTES",
    "SUPPORTED_JOINT_TYPES", "URDF_JOINT_TYPES", "Chain", "MeshWarning", "PlanarArm",
    "chain_from_model", "end_links", "home_pose", "load_chain", "load_urdf_model", "package_name",
    "package_roots", "paper_arm", "planar_view", "position_ik", "resolve_mesh",
]
