# SemanticPOSS's standard 13-class learning map (DATASETS.md section 5): the order of COSMIX
# `utils/datasets/semanticposs.py` / `_resources/semanticposs.yaml` (CENet's is the same, shifted by one),
# written in SemanticKITTI's form: class i + 1 here is COSMIX's train id i, 0 = ignore.
# Raw ids are the lower 16 bits of a .label word (the upper 16 hold the instance id).
dataset: semanticposs
source: "raw ids: CENet config/labels/semantic-poss.yaml and COSMIX _resources/semanticposs.yaml; map: COSMIX utils/datasets/semanticposs.py (VERIFIED, secondary: SemanticPOSS has no official code); the generator POSSGEN writes ground = 22, 0 = unlabelled"
labels:
  0: unlabeled
  1: not know
  2: don't care
  3: don't care
  4: 1 person
  5: 2+ person
  6: rider
  7: car
  8: trunk
  9: plants
  10: traffic sign 1
  11: traffic sign 2
  12: traffic sign 3
  13: pole
  14: trashcan
  15: building
  16: cone/stone
  17: fence
  18: not know
  19: not know
  20: not know
  21: bike
  22: ground
learning_map:
  0: 0
  1: 0
  2: 0
  3: 0
  4: 1
  5: 1
  6: 2
  7: 3
  8: 4
  9: 5
  10: 6
  11: 6
  12: 6
  13: 7
  14: 8
  15: 9
  16: 10
  17: 11
  18: 0
  19: 0
  20: 0
  21: 12
  22: 13
learning_map_inv:
  0: 0
  1: 4
  2: 6
  3: 7
  4: 8
  5: 9
  6: 10
  7: 13
  8: 14
  9: 15
  10: 16
  11: 17
  12: 21
  13: 22
class_names: [person, rider, car, trunk, plants, traffic-sign, pole, trashcan, building, cone/stone, fence, bike, ground]
