"""CLIPSeg's text prompts: several phrasings per nuScenes-16 class, plus "ignore" prompts for the sky.

Every prompt is one output channel of the exported model (its logits map); the sidecar maps each
prompt to its class, so a pixel takes the class of its best-scoring prompt (the folding is the
sidecar's, not the graph's: the per-prompt maps stay inspectable). The ignore prompts give sky
pixels somewhere to go that is not a class. Edit this list and re-export to change the vocabulary.
"""

from __future__ import annotations

from superflow.pipeline.superpixels.onnx_sidecar import IGNORE

PROMPTS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("barrier", ("a concrete traffic barrier", "a road barrier", "a jersey barrier")),
    ("bicycle", ("a bicycle", "a cyclist riding a bike", "a parked bike")),
    ("bus", ("a bus", "a city bus", "a coach bus")),
    ("car", ("a car", "a sedan", "a parked car")),
    ("construction_vehicle", ("a construction vehicle", "an excavator", "a bulldozer")),
    ("motorcycle", ("a motorcycle", "a scooter", "a motorbike rider")),
    ("pedestrian", ("a pedestrian", "a person walking", "people on the street")),
    ("traffic_cone", ("a traffic cone", "an orange cone", "a safety cone")),
    ("trailer", ("a trailer", "a truck trailer", "a semi-trailer")),
    ("truck", ("a truck", "a lorry", "a pickup truck")),
    ("driveable_surface", ("a road", "asphalt street", "a driveable lane")),
    ("other_flat", ("a traffic island", "a curb", "a rail track")),
    ("sidewalk", ("a sidewalk", "a pavement for pedestrians", "a footpath")),
    ("terrain", ("grass", "soil", "a lawn")),
    ("manmade", ("a building", "a wall", "a pole")),
    ("vegetation", ("a tree", "bushes", "vegetation")),
    (IGNORE, ("the sky", "clouds")),
)


def prompt_vocabulary() -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(prompts, their classes), one entry per output channel, in `PROMPTS` order."""
    prompts = tuple(p for _, phrasings in PROMPTS for p in phrasings)
    classes = tuple(c for c, phrasings in PROMPTS for _ in phrasings)
    return prompts, classes
