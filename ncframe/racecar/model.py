"""The MuJoCo world: a raised track ring on a slower floor, and a three-wheeled robot.

Generated as MJCF from :class:`CarSpec` so every physical number lives in one documented place
(docs/racecar.md explains each choice). Lengths are metres, masses kilograms, angles radians.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import mujoco
import numpy as np

from .track import SCALE, TRACK, Track


@dataclass(frozen=True)
class CarSpec:
    """Physical parameters of the robot and the world."""

    # world
    edge_height: float = 0.007  # the track surface stands 7 mm above the floor
    track_friction: float = 1.2  # rubber tyres on a painted board
    floor_friction: float = 0.7  # the lower, slower surface: less grip ...
    floor_drag: float = 0.15  # ... and rolling resistance (fraction of weight, per off-track wheel's share)
    # robot geometry: a 10 cm three-wheeler (a 0.6 scale model of a 17 cm design)
    wheel_radius: float = 0.015
    front_x: float = 0.042  # front wheel ahead of the body origin
    wheelbase: float = 0.072  # rear axle 0.03 behind the body origin
    rear_track: float = 0.084
    chassis_size: tuple[float, float, float] = (0.051, 0.027, 0.006)  # box half-sizes
    chassis_mass: float = 0.076
    payload_mass: float = 0.054  # battery block on top: raises the centre of mass
    payload_size: tuple[float, float, float] = (0.018, 0.015, 0.006)
    payload_pos: tuple[float, float, float] = (-0.012, 0.0, 0.018)  # above the axle line
    wheel_mass: float = 0.0043
    # actuators
    max_speed: float = 3.1  # m/s at full speed command (wheel surface speed)
    drive_torque: float = 0.0104  # N m stall limit of the front-wheel motor
    drive_gain: float = 0.0004  # N m per rad/s of wheel speed error (velocity servo)
    max_steer: float = 0.55  # rad (31.5 degrees) either side
    steer_gain: float = 0.078  # N m / rad position servo
    steer_damping: float = 0.0012  # N m s / rad
    steer_torque: float = 0.0078  # N m limit
    # numerics
    timestep: float = 0.01

    @property
    def rear_x(self) -> float:
        return self.front_x - self.wheelbase

    def as_dict(self) -> dict:
        return asdict(self)


def track_boxes(track: Track = TRACK) -> list[tuple[np.ndarray, np.ndarray]]:
    """The four raised strips of the ring as (centre xy, half-size xy) in metres."""
    (olo, ohi), (ilo, ihi) = track.outer, track.inner
    boxes = []
    for ylo, yhi in ((olo[1], ilo[1]), (ihi[1], ohi[1])):  # bottom and top strips, full length
        boxes.append(((olo[0], ylo), (ohi[0], yhi)))
    for xlo, xhi in ((olo[0], ilo[0]), (ihi[0], ohi[0])):  # left and right, between them
        boxes.append(((xlo, ilo[1]), (xhi, ihi[1])))
    out = []
    for lo, hi in boxes:
        lo, hi = np.array(lo) * SCALE, np.array(hi) * SCALE
        out.append(((lo + hi) / 2, (hi - lo) / 2))
    return out


def mjcf(spec: CarSpec = CarSpec(), track: Track = TRACK) -> str:
    """The MJCF document of the world with the car at the start line."""
    s = spec
    r = s.wheel_radius
    h = s.edge_height
    boxes = "\n".join(
        f'    <geom name="track{i}" type="box" pos="{c[0]:.6f} {c[1]:.6f} {h / 2:.6f}" '
        f'size="{hs[0]:.6f} {hs[1]:.6f} {h / 2:.6f}" friction="{s.track_friction} 0.005 0.0001" '
        f'class="world" rgba="0.35 0.35 0.38 1"/>'
        for i, (c, hs) in enumerate(track_boxes(track))
    )
    cx, cy, cz = s.chassis_size
    px, py, pz = s.payload_pos
    sx, sy, sz = s.payload_size
    k = r / 0.025  # inertias of the small parts follow the robot's size (k^5)
    omega = s.max_speed / r
    # island and midphase off: one kinematic tree and a handful of geoms gain nothing from either, and
    # skipping them makes every step ~11 % cheaper with bit-identical results (docs/racecar.md, Speed).
    return f"""<mujoco model="racecar">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{s.timestep}" integrator="implicitfast" iterations="4" ls_iterations="4"
          tolerance="1e-8" noslip_iterations="0">
    <flag island="disable" midphase="disable"/>
  </option>
  <default>
    <default class="world"><geom contype="0" conaffinity="1" condim="3"/></default>
    <default class="car"><geom contype="1" conaffinity="0" condim="3" friction="{s.track_friction} 0.005 0.0001"/></default>
  </default>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1" class="world"
          friction="{s.floor_friction} 0.005 0.0001" rgba="0.25 0.45 0.2 1"/>
{boxes}
    <body name="car" pos="0 0 {h + r + 0.001:.4f}">
      <freejoint name="car"/>
      <geom name="chassis" class="car" type="box" pos="{-0.06 * cx:.4f} 0 {0.8 * cz + cz:.4f}" size="{cx} {cy} {cz}" mass="{s.chassis_mass}" rgba="0.1 0.3 0.8 1"/>
      <geom name="payload" class="car" type="box" pos="{px} {py} {pz}" size="{sx} {sy} {sz}" mass="{s.payload_mass}" rgba="0.9 0.7 0.1 1"/>
      <body name="steer" pos="{s.front_x} 0 0">
        <joint name="steer" type="hinge" axis="0 0 1" range="{-s.max_steer} {s.max_steer}" damping="{s.steer_damping}" armature="{0.0002 * k**5:.3g}"/>
        <geom name="fork" class="car" type="sphere" size="{0.24 * r:.4f}" pos="0 0 {r}" mass="{0.5 * s.wheel_mass}" contype="0"/>
        <body name="front_wheel">
          <joint name="drive" type="hinge" axis="0 1 0" armature="{5e-5 * k**5:.3g}" damping="{1e-5 * k**4.5:.3g}"/>
          <geom name="front_wheel" class="car" type="sphere" size="{r}" mass="{s.wheel_mass}" rgba="0.1 0.1 0.1 1"/>
        </body>
      </body>
      <body name="rear_left" pos="{s.rear_x} {s.rear_track / 2} 0">
        <joint name="rear_left" type="hinge" axis="0 1 0" armature="{2e-5 * k**5:.3g}" damping="{1e-5 * k**4.5:.3g}"/>
        <geom name="rear_left" class="car" type="sphere" size="{r}" mass="{s.wheel_mass}" rgba="0.1 0.1 0.1 1"/>
      </body>
      <body name="rear_right" pos="{s.rear_x} {-s.rear_track / 2} 0">
        <joint name="rear_right" type="hinge" axis="0 1 0" armature="{2e-5 * k**5:.3g}" damping="{1e-5 * k**4.5:.3g}"/>
        <geom name="rear_right" class="car" type="sphere" size="{r}" mass="{s.wheel_mass}" rgba="0.1 0.1 0.1 1"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <velocity name="drive" joint="drive" kv="{s.drive_gain}" ctrlrange="{-omega:.4f} {omega:.4f}" forcerange="{-s.drive_torque} {s.drive_torque}"/>
    <position name="steer" joint="steer" kp="{s.steer_gain}" ctrlrange="{-s.max_steer} {s.max_steer}" forcerange="{-s.steer_torque} {s.steer_torque}"/>
  </actuator>
</mujoco>
"""


def build_model(spec: CarSpec = CarSpec(), track: Track = TRACK) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(mjcf(spec, track))
