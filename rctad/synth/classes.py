"""Object classes of the synthetic world: nuScenes category names, sizes, attributes and looks.

Sizes are [w, l, h] means close to the nuScenes per-class averages, jittered per instance. A look
is a stack of horizontal bands (fraction of height, colour choices) drawn on the vertical faces, plus
a top colour: vehicles get a dark window band, pedestrians trousers / shirt / head, cones a white
stripe, barriers red and white. Colours are RGB and jittered per instance (distinct but not constant).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# The 23 nuScenes object categories with their lidarseg index (category.json "index").
CATEGORIES = (
    ("animal", 1), ("human.pedestrian.adult", 2), ("human.pedestrian.child", 3),
    ("human.pedestrian.construction_worker", 4), ("human.pedestrian.personal_mobility", 5),
    ("human.pedestrian.police_officer", 6), ("human.pedestrian.stroller", 7),
    ("human.pedestrian.wheelchair", 8), ("movable_object.barrier", 9), ("movable_object.debris", 10),
    ("movable_object.pushable_pullable", 11), ("movable_object.trafficcone", 12),
    ("static_object.bicycle_rack", 13), ("vehicle.bicycle", 14), ("vehicle.bus.bendy", 15),
    ("vehicle.bus.rigid", 16), ("vehicle.car", 17), ("vehicle.construction", 18),
    ("vehicle.emergency.ambulance", 19), ("vehicle.emergency.police", 20), ("vehicle.motorcycle", 21),
    ("vehicle.trailer", 22), ("vehicle.truck", 23),
)
ATTRIBUTES = (
    ("vehicle.moving", "Vehicle is moving."),
    ("vehicle.stopped", "Vehicle, with a driver/rider in/on it, is currently stationary but has an intent to move."),
    ("vehicle.parked", "Vehicle is stationary (usually for longer duration) with no immediate intent to move."),
    ("cycle.with_rider", "There is a rider on the bicycle or motorcycle."),
    ("cycle.without_rider", "There is NO rider on the bicycle or motorcycle."),
    ("pedestrian.sitting_lying_down", "The human is sitting or lying down."),
    ("pedestrian.standing", "The human is standing."),
    ("pedestrian.moving", "The human is moving."),
)
VISIBILITY = (("1", "v0-40", "visibility of whole object is between 0 and 40%"),
              ("2", "v40-60", "visibility of whole object is between 40 and 60%"),
              ("3", "v60-80", "visibility of whole object is between 60 and 80%"),
              ("4", "v80-100", "visibility of whole object is between 80 and 100%"))

_DARK = ((40, 44, 52), (30, 32, 36), (55, 60, 70))
_SKIN = ((224, 172, 140), (190, 140, 100), (140, 95, 65), (95, 65, 45))


@dataclass(frozen=True)
class Look:
    bands: tuple        # ((top_fraction, colour_choices), ...) bottom to top; fractions increasing to 1
    top: tuple | None   # colour choices of the top face (None: same as the last band)


@dataclass(frozen=True)
class ObjectClass:
    name: str           # detection name
    category: str       # nuScenes category
    wlh: tuple          # mean size (m)
    jitter: float       # relative size jitter
    look: Look


def _c(*cols):
    return tuple(cols)


CAR_BODY = _c((200, 30, 30), (30, 60, 170), (235, 235, 235), (170, 175, 180), (25, 25, 28), (30, 110, 60),
              (220, 180, 40), (120, 30, 90))
CLASSES = {
    "car": ObjectClass("car", "vehicle.car", (1.95, 4.6, 1.6), 0.08, Look(
        ((0.15, _DARK), (0.6, CAR_BODY), (0.92, _c((60, 80, 100), (45, 55, 70))), (1.0, CAR_BODY)), None)),
    "truck": ObjectClass("truck", "vehicle.truck", (2.5, 6.9, 2.9), 0.12, Look(
        ((0.18, _DARK), (1.0, _c((240, 240, 235), (210, 200, 80), (60, 90, 160), (150, 40, 30)))),
        _c((225, 225, 225)))),
    "bus": ObjectClass("bus", "vehicle.bus.rigid", (2.95, 11.2, 3.4), 0.06, Look(
        ((0.12, _DARK), (0.5, _c((200, 40, 40), (30, 140, 80), (30, 90, 190))),
         (0.85, _c((70, 90, 110),)), (1.0, _c((230, 230, 230),))), None)),
    "trailer": ObjectClass("trailer", "vehicle.trailer", (2.9, 12.0, 3.8), 0.08, Look(
        ((0.25, _DARK), (1.0, _c((190, 195, 200), (150, 155, 160), (120, 60, 40), (235, 225, 200)))), None)),
    "construction_vehicle": ObjectClass("construction_vehicle", "vehicle.construction", (2.8, 6.4, 3.2), 0.1, Look(
        ((0.3, _DARK), (0.75, _c((245, 180, 20), (240, 130, 20))), (1.0, _c((60, 60, 60),))), None)),
    "barrier": ObjectClass("barrier", "movable_object.barrier", (2.5, 0.5, 1.0), 0.05, Look(
        ((0.35, _c((235, 235, 235),)), (0.7, _c((210, 30, 30), (230, 120, 20))), (1.0, _c((235, 235, 235),))), None)),
    "motorcycle": ObjectClass("motorcycle", "vehicle.motorcycle", (0.8, 2.1, 1.5), 0.08, Look(
        ((0.45, _c((20, 20, 22), (60, 60, 65))), (0.85, _c((180, 20, 20), (20, 20, 140), (200, 200, 200), (30, 90, 40))),
         (1.0, _c((240, 240, 240), (20, 20, 20)))), None)),
    "bicycle": ObjectClass("bicycle", "vehicle.bicycle", (0.6, 1.7, 1.3), 0.08, Look(
        ((0.5, _c((90, 90, 95), (20, 110, 160), (160, 30, 30))), (0.88, _c((50, 160, 70), (230, 200, 40), (200, 80, 140))),
         (1.0, _SKIN)), None)),
    "pedestrian": ObjectClass("pedestrian", "human.pedestrian.adult", (0.67, 0.73, 1.75), 0.08, Look(
        ((0.47, _c((30, 35, 70), (25, 25, 25), (150, 130, 90), (90, 90, 95))),
         (0.87, _c((210, 40, 40), (40, 120, 200), (240, 240, 240), (240, 200, 40), (60, 150, 70), (130, 60, 160))),
         (1.0, _SKIN)), None)),
    "traffic_cone": ObjectClass("traffic_cone", "movable_object.trafficcone", (0.42, 0.42, 0.9), 0.1, Look(
        ((0.1, _c((30, 30, 30),)), (0.55, _c((250, 110, 20),)), (0.75, _c((245, 245, 245),)), (1.0, _c((250, 110, 20),))), None)),
}
# The other 13 categories' objects (none maps to a detection class: the devkit's
# category_to_detection_name returns None for each), placed by others.py. Sizes are our estimates of
# such objects (a wheelie bin, a trash bag, a stroller, a dog, a van ambulance); a bicycle rack's box is
# the rack area with its bicycles (the annotator instructions), drawn as a low rail (RACK_RAIL).
OTHER_CLASSES = {
    "pushable_pullable": ObjectClass("", "movable_object.pushable_pullable", (0.6, 0.75, 1.05), 0.12, Look(
        ((0.15, _c((25, 25, 25),)), (1.0, _c((30, 90, 40), (40, 60, 130), (90, 90, 95), (200, 150, 30)))), None)),
    "debris": ObjectClass("", "movable_object.debris", (0.6, 1.0, 0.7), 0.25, Look(
        ((1.0, _c((20, 20, 22), (120, 100, 70), (90, 95, 60), (150, 150, 150))),), None)),
    "bicycle_rack": ObjectClass("", "static_object.bicycle_rack", (2.0, 4.0, 1.3), 0.0, Look(
        ((0.3, _c((120, 120, 125),)), (1.0, _c((170, 170, 175), (60, 60, 65)))), None)),
    "stroller": ObjectClass("", "human.pedestrian.stroller", (0.6, 0.95, 1.1), 0.08, Look(
        ((0.35, _c((25, 25, 28),)), (1.0, _c((40, 60, 120), (120, 40, 60), (60, 60, 60), (200, 190, 170)))), None)),
    "wheelchair": ObjectClass("", "human.pedestrian.wheelchair", (0.7, 1.1, 1.35), 0.06, Look(
        ((0.4, _c((35, 35, 38),)), (0.75, _c((30, 35, 70), (90, 90, 95), (150, 130, 90))), (1.0, _SKIN)), None)),
    "personal_mobility": ObjectClass("", "human.pedestrian.personal_mobility", (0.6, 1.2, 1.8), 0.06, Look(
        ((0.12, _c((30, 30, 30),)), (0.5, _c((30, 35, 70), (25, 25, 25))), (0.88, _c((230, 230, 230), (40, 120, 200), (210, 40, 40))),
         (1.0, _SKIN)), None)),
    "animal": ObjectClass("", "animal", (0.35, 0.85, 0.6), 0.2, Look(
        ((0.45, _c((90, 60, 35), (30, 28, 26), (200, 190, 170))), (1.0, _c((120, 80, 45), (40, 36, 32), (220, 210, 190)))),
        None)),
    "ambulance": ObjectClass("", "vehicle.emergency.ambulance", (2.2, 6.0, 2.7), 0.05, Look(
        ((0.15, _DARK), (0.55, _c((245, 245, 240),)), (0.7, _c((215, 30, 30), (240, 200, 30))), (1.0, _c((245, 245, 240),))),
        None)),
    "police": ObjectClass("", "vehicle.emergency.police", (1.95, 4.8, 1.65), 0.05, Look(
        ((0.15, _DARK), (0.6, _c((245, 245, 245), (30, 40, 90))), (0.9, _c((60, 80, 100),)), (1.0, _c((30, 60, 200),))),
        None)),
}
RACK_RAIL = (0.15, 0.75)   # width, height (m) of the drawn rail along a rack's far edge


def object_class(cls: str) -> ObjectClass:
    """A detection class's or another category's object class."""
    return CLASSES[cls] if cls in CLASSES else OTHER_CLASSES[cls]


# Pedestrian sub-categories (all map to the "pedestrian" detection class).
PEDESTRIAN_CATEGORIES = (("human.pedestrian.adult", 0.8, 1.0), ("human.pedestrian.child", 0.1, 0.72),
                         ("human.pedestrian.construction_worker", 0.07, 1.0), ("human.pedestrian.police_officer", 0.03, 1.0))
WORKER_SHIRT = ((250, 140, 20), (230, 230, 40))


def sample_size(cls: str, rng: np.random.Generator, scale: float = 1.0) -> tuple[float, float, float]:
    oc = object_class(cls)
    f = 1 + oc.jitter * np.clip(rng.standard_normal(3), -2, 2)
    w, l, h = (np.asarray(oc.wlh) * f)
    return float(w), float(l), float(h * scale)


def sample_colours(cls: str, rng: np.random.Generator, category: str = "") -> tuple:
    """Per-instance band colours (bottom to top) and top colour, each jittered by up to +-12 %."""
    look = object_class(cls).look
    jit = rng.uniform(0.88, 1.12)
    cols = []
    for i, (_, choices) in enumerate(look.bands):
        if category == "human.pedestrian.construction_worker" and i == 1:
            choices = WORKER_SHIRT
        base = np.asarray(choices[int(rng.integers(len(choices)))], float)
        cols.append(tuple(float(v) for v in np.clip(base * jit * rng.uniform(0.94, 1.06, 3), 0, 255)))
    # vehicles with a repeated body colour keep one colour for both body bands
    if cls == "car":
        cols[3] = cols[1]
    top = cols[-1] if look.top is None else tuple(float(v) for v in look.top[int(rng.integers(len(look.top)))])
    return tuple(cols), top


def band_fractions(cls: str) -> tuple[float, ...]:
    return tuple(b for b, _ in object_class(cls).look.bands)


def attribute_for(cls: str, speed: float, parked: bool, has_rider: bool) -> str:
    """One nuScenes attribute for an annotation, by the annotator instructions' rules
    (nuscenes-devkit docs/instructions_nuscenes.md, "Attributes"): vehicles with four or more wheels
    (emergency vehicles included) get vehicle.*, bicycles, motorcycles and personal mobility vehicles
    cycle.*, humans pedestrian.* (strollers and wheelchairs: their category is human.pedestrian.* and
    the box includes the person in it); cones, barriers, debris, pushable / pullable objects, bicycle
    racks and animals none ("")."""
    if cls in ("traffic_cone", "barrier", "debris", "pushable_pullable", "bicycle_rack", "animal"):
        return ""
    if cls in ("pedestrian", "stroller", "wheelchair"):
        return "pedestrian.moving" if speed > 0.3 else "pedestrian.standing"
    if cls in ("bicycle", "motorcycle", "personal_mobility"):
        return "cycle.with_rider" if has_rider else "cycle.without_rider"
    if parked:
        return "vehicle.parked"
    return "vehicle.moving" if speed > 0.5 else "vehicle.stopped"
