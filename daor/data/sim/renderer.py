"""The simulator's renderer: a described scene to pixels, with pybullet's CPU tiny renderer,
which gives the same pixels for the same inputs on any machine and process."""

from __future__ import annotations

import math

import numpy as np

from daor.data.sim.meshes import load_mesh, mark_pose, require_pybullet
from daor.data.sim.quaternions import quat_between, quat_from_axis_angle
from daor.data.sim.scene import (
    GRIPPER_RGBA,
    MARK_COLOURS,
    MARK_RADIUS,
    OCCLUDER_HIDDEN,
    OCCLUDER_RADIUS,
    PALETTE,
    REBUILD_RESET,
    TV_CENTRE,
    TV_SIZE,
    TV_TILES,
    Camera,
    Clutter,
    ObjectSpec,
    TrackScene,
    arm_side,
)


class Renderer:
    """One pybullet DIRECT client that renders whole tracks."""

    def __init__(self, camera: Camera) -> None:
        p = require_pybullet()
        self.p = p
        self.camera = camera
        self.client = p.connect(p.DIRECT)
        self._kept: dict | None = None  # what `rebuild` keeps between scenes

    def close(self) -> None:
        if self.client >= 0:
            self.p.disconnect(physicsClientId=self.client)
            self.client = -1

    def _body(self, shape: int, position, orientation=(0, 0, 0, 1)) -> int:
        return self.p.createMultiBody(
            baseMass=0, baseVisualShapeIndex=shape, basePosition=list(position),
            baseOrientation=list(orientation), physicsClientId=self.client,
        )

    def _visual(self, rgb, **kwargs) -> int:
        return self.p.createVisualShape(
            rgbaColor=[*rgb, 1.0][:4], specularColor=[0.3, 0.3, 0.3],
            physicsClientId=self.client, **kwargs,
        )

    def _object_shapes(self, obj: ObjectSpec) -> list[tuple[int, tuple, tuple]]:
        """Visual shapes of the object and its mark, each with its pose in the object frame."""
        p = self.p
        soup, normals = load_mesh(obj.mesh)
        shape = self._visual(
            PALETTE[obj.colour], shapeType=p.GEOM_MESH, vertices=soup.tolist(),
            indices=list(range(len(soup))), normals=normals.tolist(),
        )
        parts = [(shape, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))]
        if obj.mark is not None:
            point, direction = mark_pose(obj.mesh, obj.mark.spot)
            disc = self._visual(MARK_COLOURS[obj.mark.colour], shapeType=p.GEOM_CYLINDER,
                                radius=MARK_RADIUS, length=0.04)
            centre = tuple(point + 0.02 * direction)
            turn = quat_between(np.array([0.0, 0.0, 1.0]), direction)
            parts.append((disc, centre, turn))
        return parts

    def _build_object(self, obj: ObjectSpec,
                      shapes: list[tuple[int, tuple, tuple]] | None = None
                      ) -> list[tuple[int, tuple, tuple]]:
        """Bodies of the object and its mark (from `shapes` if given), with their poses."""
        shapes = self._object_shapes(obj) if shapes is None else shapes
        return [(self._body(shape, pos), pos, quat) for shape, pos, quat in shapes]

    def _build_gripper(self) -> list[tuple[int, tuple, tuple]]:
        """Two fingers pinching the object from above, a palm and the wrist, in the wrist frame."""
        p = self.p
        finger = self._visual(GRIPPER_RGBA[:3], shapeType=p.GEOM_BOX, halfExtents=[0.08, 0.2, 0.4])
        palm = self._visual(GRIPPER_RGBA[:3], shapeType=p.GEOM_BOX, halfExtents=[0.7, 0.24, 0.12])
        wrist = self._visual((0.45, 0.45, 0.5), shapeType=p.GEOM_CYLINDER, radius=0.26,
                             length=1.6)
        layout = [(finger, (0.55, 0.0, 0.95)), (finger, (-0.55, 0.0, 0.95)),
                  (palm, (0.0, 0.0, 1.45)), (wrist, (0.0, 0.0, 2.35))]
        return [(self._body(s, pos), pos, (0.0, 0.0, 0.0, 1.0)) for s, pos in layout]

    def _build_background(self, scene: TrackScene) -> list[tuple[int, Clutter]]:
        self._build_wall(scene)
        return self._build_clutter(scene)

    def _build_wall(self, scene: TrackScene) -> int:
        """The back wall, in the scene's tint."""
        wall = self._visual(scene.wall_rgb, shapeType=self.p.GEOM_BOX, halfExtents=[12, 0.1, 12])
        return self._body(wall, (0.0, 8.0, 0.0))

    def _build_clutter(self, scene: TrackScene) -> list[tuple[int, Clutter]]:
        p = self.p
        bodies = []
        for item in scene.clutter:
            if item.shape == "box":
                shape = self._visual(item.rgb, shapeType=p.GEOM_BOX, halfExtents=list(item.size))
            elif item.shape == "sphere":
                shape = self._visual(item.rgb, shapeType=p.GEOM_SPHERE, radius=item.size[0])
            else:
                shape = self._visual(item.rgb, shapeType=p.GEOM_CYLINDER, radius=item.size[0],
                                     length=2 * item.size[2])
            bodies.append((self._body(shape, item.position), item))
        return bodies

    def _build_tv(self, scene: TrackScene) -> list[int]:
        """The screen's tiles, left to right and top to bottom (none without a screen)."""
        if scene.tv_seed is None:
            return []
        p = self.p
        cols, rows = TV_TILES
        w, h = TV_SIZE[0] / cols, TV_SIZE[1] / rows
        tile = self._visual((0.5, 0.5, 0.5), shapeType=p.GEOM_BOX,
                            halfExtents=[w / 2, 0.05, h / 2])
        cx, cy, cz = TV_CENTRE
        return [
            self._body(tile, (cx + (i - (cols - 1) / 2) * w, cy, cz + ((rows - 1) / 2 - j) * h))
            for j in range(rows) for i in range(cols)
        ]

    def _build_occluder(self) -> int:
        """The foreground occluder, a sphere that `frame` moves into view or out of it."""
        shape = self._visual((0.5, 0.5, 0.5), shapeType=self.p.GEOM_SPHERE,
                             radius=OCCLUDER_RADIUS)
        return self._body(shape, OCCLUDER_HIDDEN)

    def _place_occluder(self, index: int) -> None:
        present, x, y, z, shade = self._occluders[index]
        p, client = self.p, self.client
        if not present:
            p.resetBasePositionAndOrientation(self._occluder, OCCLUDER_HIDDEN, (0, 0, 0, 1),
                                              physicsClientId=client)
            return
        ox, _, oz = self._scene.camera_offset
        centre = (ox + x, y, self.camera.target_z + oz + z)
        p.resetBasePositionAndOrientation(self._occluder, centre, (0, 0, 0, 1),
                                          physicsClientId=client)
        p.changeVisualShape(self._occluder, -1, rgbaColor=[shade, shade, shade, 1.0],
                            physicsClientId=client)

    def _wrist(self, scene: TrackScene, angle: float) -> tuple[float, ...]:
        """The wrist orientation (quaternion) at joint `angle` (radians)."""
        p, side = self.p, arm_side(scene.arm)
        tilt = math.radians(self.camera.arm_tilt_deg)
        base = quat_from_axis_angle((0.0, 1.0, 0.0), -side * tilt)  # z towards the arm's side
        # phase: the grasp's front (+x) faces the camera (-y) at mark_facing_deg after the start
        phase = -math.pi / 2 - side * math.radians(self.camera.mark_facing_deg)
        turn = quat_from_axis_angle((0, 0, 1), phase + side * (angle - scene.start_angle))
        return p.multiplyTransforms((0, 0, 0), base, (0, 0, 0), turn)[1]

    def _view(self, scene: TrackScene) -> tuple[list[float], list[float]]:
        p, cam = self.p, self.camera
        ox, oy, oz = scene.camera_offset
        target = [ox, 0.0, cam.target_z + oz]
        eye = [ox, -cam.distance * (1.0 + oy), cam.target_z + oz + 0.4]
        view = p.computeViewMatrix(eye, target, [0, 0, 1], physicsClientId=self.client)
        proj = p.computeProjectionMatrixFOV(cam.fov_deg, 1.0, 0.1, 30.0,
                                            physicsClientId=self.client)
        return view, proj

    def build(self, obj: ObjectSpec, scene: TrackScene) -> None:
        """Put `obj`, the gripper and `scene` into the renderer, replacing what was there.

        Then `frame` renders the held object at any joint angle: a recorded track is the
        frames at its angles, a live episode the frames at the angles a policy turns to.
        """
        p = self.p
        p.resetSimulation(physicsClientId=self.client)
        self._kept = None
        self._scene = scene
        self._held = self._build_object(obj)
        self._gripper = self._build_gripper()
        self._clutter = self._build_background(scene)
        self._tv = self._build_tv(scene)
        self._occluder = self._build_occluder()
        self._prepare(scene)

    def rebuild(self, obj: ObjectSpec, scene: TrackScene) -> None:
        """As `build`, faster for many short episodes (the live environment): the gripper, the
        wall and the screen are kept, and each object's shapes are made once and reused; only
        the object's bodies and the clutter are made anew. The images are those of `build`
        (tested pixel for pixel)."""
        p, client = self.p, self.client
        tv = scene.tv_seed is not None
        # clutter shapes are never freed short of a reset: start afresh now and then
        if self._kept is None or self._kept["tv"] != tv or self._kept["scenes"] >= REBUILD_RESET:
            p.resetSimulation(physicsClientId=client)
            self._gripper = self._build_gripper()
            self._kept = {"tv": tv, "wall": self._build_wall(scene), "shapes": {},
                          "bodies": [], "scenes": 0}
            self._tv = self._build_tv(scene)
            self._occluder = self._build_occluder()
        kept = self._kept
        for body in kept["bodies"]:
            p.removeBody(body, physicsClientId=client)
        p.changeVisualShape(kept["wall"], -1, rgbaColor=[*scene.wall_rgb, 1.0],
                            physicsClientId=client)
        if obj.name not in kept["shapes"]:
            kept["shapes"][obj.name] = self._object_shapes(obj)
        self._scene = scene
        self._held = self._build_object(obj, kept["shapes"][obj.name])
        self._clutter = self._build_clutter(scene)
        kept["bodies"] = [b for b, _, _ in self._held] + [b for b, _ in self._clutter]
        kept["scenes"] += 1
        self._prepare(scene)

    def _prepare(self, scene: TrackScene) -> None:
        """What `frame` needs of a scene beyond its bodies."""
        self._tv_rgb = scene.tv_colours() if self._tv else None
        self._view_proj = self._view(scene)
        self._wobble = scene.wobble()
        self._occluders = scene.occluders()

    def frame(self, angle: float, index: int) -> np.ndarray:
        """(S, S, 3) uint8 image at joint `angle` (radians) of the built scene.

        `index` (0 ≤ index < scene.frames) picks what changes with time rather than with the
        angle: the object's wobble in the grasp, the video on the screen, the clutter's drift,
        whether something passes in front of the object.
        """
        p, cam, client, scene = self.p, self.camera, self.client, self._scene
        wrist = self._wrist(scene, float(angle))
        _, held_q = p.multiplyTransforms((0, 0, 0), wrist, (0, 0, 0), self._wobble[index])
        _, obj_q = p.multiplyTransforms((0, 0, 0), held_q, (0, 0, 0), scene.grasp)
        for body, pos, quat in self._held:
            self._place(body, (0, 0, 0), obj_q, pos, quat)
        for body, pos, quat in self._gripper:
            self._place(body, (0, 0, 0), wrist, pos, quat)
        for body, item in self._clutter:
            pos = [x + index * v for x, v in zip(item.position, item.velocity, strict=True)]
            p.resetBasePositionAndOrientation(body, pos, (0, 0, 0, 1), physicsClientId=client)
        for k, body in enumerate(self._tv):
            p.changeVisualShape(body, -1, rgbaColor=[*self._tv_rgb[index, k], 1.0],
                                physicsClientId=client)
        self._place_occluder(index)
        size = cam.image_size
        view, proj = self._view_proj
        _, _, rgba, _, _ = p.getCameraImage(
            size, size, view, proj, lightDirection=list(scene.light_direction),
            lightColor=list(scene.light_rgb), lightDistance=10.0, shadow=int(cam.shadows),
            lightAmbientCoeff=scene.light_coeffs[0], lightDiffuseCoeff=scene.light_coeffs[1],
            lightSpecularCoeff=scene.light_coeffs[2], renderer=p.ER_TINY_RENDERER,
            flags=p.ER_NO_SEGMENTATION_MASK, physicsClientId=client,
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(size, size, 4)[:, :, :3]

    def render_track(self, obj: ObjectSpec, scene: TrackScene) -> tuple[np.ndarray, np.ndarray]:
        """Images (F, S, S, 3) uint8 and joint angles (F,) float32 of one track."""
        self.build(obj, scene)
        angles = scene.angles()
        size = self.camera.image_size
        images = np.empty((len(angles), size, size, 3), dtype=np.uint8)
        for i, angle in enumerate(angles.astype(np.float64)):
            images[i] = self.frame(float(angle), i)
        return images, angles

    def _place(self, body: int, frame_pos, frame_q, pos, quat) -> None:
        world_pos, world_q = self.p.multiplyTransforms(frame_pos, frame_q, pos, quat)
        self.p.resetBasePositionAndOrientation(body, world_pos, world_q,
                                               physicsClientId=self.client)
