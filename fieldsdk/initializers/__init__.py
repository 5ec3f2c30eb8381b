"""Initializers: the geometric root estimates, vectorised over all players and frames.

* :mod:`~fieldsdk.initializers.ray_ground` — the paper's ray–ground initialisation;
* :mod:`~fieldsdk.initializers.box_height` — depth from apparent size (answers in the air);
* :mod:`~fieldsdk.initializers.contact_aware` — ray-ground that lifts airborne feet;
* :mod:`~fieldsdk.initializers.skeleton_fit` — the whole skeleton fitted to its rays, feet on the pitch;
* :mod:`~fieldsdk.initializers.reference` — a slow per-player-frame twin for cross-checks.

The plugins that put them in a :class:`~fieldsdk.Pipeline` are thin adapters in
``fieldsdk_plugins.initializers``.
"""

from fieldsdk.initializers.box_height import box_height, box_height_sequence
from fieldsdk.initializers.common import lowest_foot_joint
from fieldsdk.initializers.contact_aware import contact_aware, detect_airborne
from fieldsdk.initializers.ray_ground import ray_ground, ray_ground_sequence
from fieldsdk.initializers.skeleton_fit import skeleton_fit_sequence

__all__ = ["box_height", "box_height_sequence", "contact_aware", "detect_airborne", "lowest_foot_joint",
           "ray_ground", "ray_ground_sequence", "skeleton_fit_sequence"]
