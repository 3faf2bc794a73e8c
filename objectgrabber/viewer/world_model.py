"""The world as drawn: each model's shapes from the fleet's world file (``robots/worlds``).

Model poses come live from the simulator; the shapes (box or cylinder, size, colour and pose in
the model frame) come from the world file the executor loaded. A model the world file does not
know (spawned later) is drawn as its frame only.
"""

from __future__ import annotations

from dataclasses import dataclass

from objectgrabber import transforms as tf
from objectgrabber.transforms import Matrix
from objectgrabber.viewer.errors import ViewerModelError
from robots.world_file import WorldFileError, WorldSpec, load_world


@dataclass(frozen=True)
class ModelShape:
    """One shape of a model: ``box`` size [x, y, z] m or ``cylinder`` (radius, length) m."""

    shape: str
    size: tuple[float, ...]
    pose: Matrix
    rgba: tuple[float, float, float, float]


def load_world_spec(world: str) -> WorldSpec:
    """The world file ``world`` (a name in ``robots/worlds`` or a path)."""
    try:
        return load_world(world)
    except WorldFileError as exc:
        raise ViewerModelError(str(exc)) from exc


def model_shapes(world: WorldSpec) -> dict[str, list[ModelShape]]:
    """Model name → its shapes, each placed in the model frame."""
    shapes: dict[str, list[ModelShape]] = {}
    for model in world.models:
        drawn = []
        for spec in model.shapes:
            pose = tf.from_rpy(spec.xyz, spec.rpy)
            r, g, b, a = spec.color
            if spec.shape == "box":
                size = tuple(float(s) for s in spec.size)
            else:  # world files give a cylinder as [diameter, height]
                size = (float(spec.size[0]) / 2.0, float(spec.size[1]))
            drawn.append(ModelShape(spec.shape, size, pose, (r, g, b, a)))
        shapes[model.name] = drawn
    return shapes


def first_poses(world: WorldSpec) -> dict[str, Matrix]:
    """Each model's first pose in ``world`` (shown until the simulator answers)."""
    return {m.name: tf.from_rpy(m.pose.xyz, m.pose.rpy) for m in world.models}
