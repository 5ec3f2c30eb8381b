"""Built-in geometric initializers: ``ray-ground`` (the paper's) and ``box-height``."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from fieldsdk import Initializer, RootEstimate, Sequence, StageConfig, hookimpl
from fieldsdk.initialization import box_height_sequence, ray_ground_sequence


class RayGround(Initializer):
    """Lowest foot keypoint -> undistorted ray -> pitch plane z = 0 -> minus the joint's offset."""

    name = "ray-ground"

    def initialize(self, sequence: Sequence) -> RootEstimate:
        return ray_ground_sequence(sequence)


class BoxHeightConfig(StageConfig):
    reference: Literal["keypoints", "box"] = Field(
        "keypoints", description="measure apparent size from the keypoints' spread or the box height")
    box_margin: float = Field(1.12, gt=0, description="box height / skeleton joint extent (reference=box)")
    min_joints: int = Field(6, ge=2, description="fewest valid keypoints to measure the spread")


class BoxHeight(Initializer):
    """Depth from apparent size along the ray through the 2D root; needs no ground contact."""

    name = "box-height"
    Config = BoxHeightConfig

    def initialize(self, sequence: Sequence) -> RootEstimate:
        c = self.config
        return box_height_sequence(sequence, reference=c.reference, box_margin=c.box_margin,
                                   min_joints=c.min_joints)


@hookimpl
def register_initializers(register):
    register(RayGround)
    register(BoxHeight)
