"""What a live session's picture shows: the dataset, the viewport, the camera, the transfer
function and the render settings, and a version number that every change bumps. Each change
from a client message is validated here, by the same rules as the REST doors."""
from __future__ import annotations

import math
import time
from collections.abc import Callable

from ..datasets import Dataset
from ..domain import Camera, Clip, ClipBox, TransferFunction
from ..errors import invalid
from ..protocol import render, session as spb
from ..service import Service, check_clip, check_clip_box
from ..transfer_functions import from_proto as tf_json, to_proto as tf_proto, validate_json


class Scene:
    def __init__(self, service: Service, session_id: str, on_change: Callable[[], None]):
        self.service, self._session_id, self._on_change = service, session_id, on_change
        self.dataset: Dataset | None = None
        self.width = self.height = 0
        self.camera: Camera | None = None
        self.camera_sequence, self.client_time_ms = 0, 0.0  # the client's, sent back with frames
        self.moving = False
        self.last_move = 0.0  # time.perf_counter() of the last moving camera
        self.tf: TransferFunction | None = None
        self.tf_version = 0
        self.step: float | None = None
        self.shading = False
        self.shading_chosen = False  # by the client; until then the dataset's default
        self.mode = "composite"
        self.target_fps = service.config.target_fps
        self.still_quality = 90
        self.lossless = False
        self.clip: Clip | None = None
        self.clip_box: ClipBox | None = None
        self.version = 0  # bumped by every change of what the picture shows

    def changed(self) -> None:
        self.version += 1
        self._on_change()

    def start(self, dataset: Dataset, width: int, height: int) -> None:
        """The dataset and viewport a Hello asks for (its camera follows); a transfer function
        already chosen is kept."""
        self.dataset, self.width, self.height = dataset, width, height
        self.tf = self.tf or self.service.preset(dataset.default_preset, dataset)
        if not self.shading_chosen:
            self.shading = dataset.default_shading

    def set_camera(self, camera: Camera, moving: bool, sequence: int = 0,
                   client_time_ms: float = 0.0) -> None:
        self.camera = camera
        self.camera_sequence, self.client_time_ms = sequence, client_time_ms
        self.moving = moving
        if moving:
            self.last_move = time.perf_counter()
        self.changed()

    def set_viewport(self, width: int, height: int) -> None:
        self.width, self.height = self.service.check_size(width, height)
        self.changed()

    def set_transfer_function(self, change: spb.TransferFunctionChange) -> None:
        if change.preset:
            body = tf_proto(self.service.presets.get(change.preset, self.dataset.bits))
        else:
            limit = self.service.core.transfer_function_points
            body = tf_proto(validate_json(tf_json(change.body), limit))
        self.tf_version += 1
        self.tf = TransferFunction(f"session-{self._session_id}", self.tf_version, body)
        self.changed()

    def apply(self, s: spb.SessionSettings) -> None:
        if s.HasField("step"):
            self.service.settings(1, 1, step=s.step)  # validates
            self.step = s.step
        if s.HasField("shading"):
            self.shading, self.shading_chosen = s.shading, True
        if s.mode != render.MODE_UNSPECIFIED:
            if s.mode not in (render.MODE_COMPOSITE, render.MODE_MIP):
                raise invalid(f"unknown mode {s.mode}")
            self.mode = "mip" if s.mode == render.MODE_MIP else "composite"
        if s.HasField("target_fps"):
            if not math.isfinite(s.target_fps) or not 1 <= s.target_fps <= 120:
                raise invalid("target_fps must be between 1 and 120")
            self.target_fps = s.target_fps
        if s.HasField("quality"):
            self.still_quality = self.service.check_quality(s.quality)
        if s.HasField("lossless"):
            self.lossless = s.lossless
        if s.HasField("clip"):
            n = s.clip.normal
            clip = check_clip(Clip(normal=(n.x, n.y, n.z), offset=s.clip.offset))
            self.clip = clip if any(clip.normal) else None  # a zero normal: no clip plane
        if s.HasField("clip_box"):
            lo, hi = s.clip_box.min, s.clip_box.max
            box = check_clip_box(ClipBox(min=(lo.x, lo.y, lo.z), max=(hi.x, hi.y, hi.z)))
            self.clip_box = box if any(box.min) or any(box.max) else None  # all zero: none
        self.changed()

    @property
    def final_quality(self) -> int:
        """The JPEG quality of the final frame of a still scene; 0: PNG."""
        return 0 if self.lossless else self.still_quality

    def kind(self) -> tuple:
        """What a frame's cost depends on, besides its rung: sessions that render the same kind
        of frame share what they learn of the costs."""
        # A label map's frames cost ~3x a scalar's, gradient opacity's ~1.5x (bench/RESULTS.md).
        body = self.tf.body if self.tf else None  # None before the first hello
        costly = (bool(body and body.labels), bool(body and body.gradient_opacity))
        return (self.dataset.id, self.width, self.height, self.step, self.shading, self.mode, costly)

    def render_settings(self, width: int, height: int, level: int,
                        multiresolution: bool) -> render.RenderSettings:
        return self.service.settings(width, height, step=self.step, shading=self.shading,
                                     mode=self.mode, level=level, clip=self.clip,
                                     clip_box=self.clip_box,
                                     multiresolution=multiresolution)
