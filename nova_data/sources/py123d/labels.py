"""Box labels of a py123d log in our (nuScenes) taxonomy. A log names its label enum in
the box file's metadata (``box_detection_label_class``); the values of the enums read
here are py123d 0.7.0's (``py123d/parser/registry.py``)."""

from __future__ import annotations

from nova_data.errors import SourceError
from nova_data.sources.av2.source import AV2_CATEGORY

__all__ = ["LABELS", "category_of"]

_NUSCENES = (
    "vehicle.car",
    "vehicle.truck",
    "vehicle.bus.bendy",
    "vehicle.bus.rigid",
    "vehicle.construction",
    "vehicle.emergency.ambulance",
    "vehicle.emergency.police",
    "vehicle.trailer",
    "vehicle.bicycle",
    "vehicle.motorcycle",
    "human.pedestrian.adult",
    "human.pedestrian.child",
    "human.pedestrian.construction_worker",
    "human.pedestrian.personal_mobility",
    "human.pedestrian.police_officer",
    "human.pedestrian.stroller",
    "human.pedestrian.wheelchair",
    "movable_object.trafficcone",
    "movable_object.barrier",
    "movable_object.pushable_pullable",
    "movable_object.debris",
    "static_object.bicycle_rack",
    "animal",
)
# py123d's DefaultBoxDetectionLabel (EGO 0 ... OTHER 11), the nearest of our classes.
_DEFAULT = (
    "vehicle.ego",
    "vehicle.car",
    "vehicle.tram",
    "vehicle.bicycle",
    "human.pedestrian.adult",
    "animal",
    "static_object.sign",
    "movable_object.trafficcone",
    "static_object.traffic_light",
    "movable_object.barrier",
    "movable_object.generic",
    "unknown.other",
)
_PREFIX = "py123d.parser.registry."
# label class -> value -> category. AV2's enum is its 30 categories in name order.
LABELS: dict[str, tuple[str, ...]] = {
    _PREFIX + "NuScenesBoxDetectionLabel": _NUSCENES,
    _PREFIX + "AV2SensorBoxDetectionLabel": tuple(AV2_CATEGORY[k] for k in sorted(AV2_CATEGORY)),
    "py123d.datatypes.detections.box_detection_label.DefaultBoxDetectionLabel": _DEFAULT,
}


def category_of(label_class: str, value: int, where: str) -> str:
    """The category of ``value`` of ``label_class``; SourceError naming ``where`` for an
    enum or a value this reader does not know."""
    names = LABELS.get(label_class)
    if names is None:
        raise SourceError(
            f"{where}: box labels of {label_class!r} are not read (known: {sorted(LABELS)})"
        )
    if not 0 <= value < len(names):
        raise SourceError(f"{where}: label {value} is not a value of {label_class}")
    return names[value]
