# SynLiDAR's own 19-class SemanticKITTI-compatible map (the default): 0 = ignore.
dataset: synlidar
source: >-
  xiaoaoran/SemanticSTF @ f0ebcb23f2, PointDR/core/datasets/mapping/synlidar.yaml (the SynLiDAR
  authors' map; VERIFIED, /work/shared/DATASETS.md section 7): their train ids 0..18 (SemanticKITTI's
  order) are ours 1..19, their ignore 255 is our 0; learning_map_inv as their
  reverse_label_name_mapping. Which map Seal used is UNVERIFIED: this is the default because it is
  the authors' own; dataset.label_config=synlidar-cosmix or synlidar-7 picks another.
labels:
  0: unlabeled
  1: car
  2: pick-up
  3: truck
  4: bus
  5: bicycle
  6: motorcycle
  7: other-vehicle
  8: road
  9: sidewalk
  10: parking
  11: other-ground
  12: female
  13: male
  14: kid
  15: crowd
  16: bicyclist
  17: motorcyclist
  18: building
  19: other-structure
  20: vegetation
  21: trunk
  22: terrain
  23: traffic-sign
  24: pole
  25: traffic-cone
  26: fence
  27: garbage-can
  28: electric-box
  29: table
  30: chair
  31: bench
  32: other-object
learning_map:
  0: 0     # unlabeled
  1: 1     # car
  2: 4     # pick-up
  3: 4     # truck
  4: 5     # bus
  5: 2     # bicycle
  6: 3     # motorcycle
  7: 5     # other-vehicle
  8: 9     # road
  9: 11    # sidewalk
  10: 10    # parking
  11: 12    # other-ground
  12: 6     # female
  13: 6     # male
  14: 6     # kid
  15: 6     # crowd
  16: 7     # bicyclist
  17: 8     # motorcyclist
  18: 13    # building
  19: 0     # other-structure
  20: 15    # vegetation
  21: 16    # trunk
  22: 17    # terrain
  23: 19    # traffic-sign
  24: 18    # pole
  25: 0     # traffic-cone
  26: 14    # fence
  27: 0     # garbage-can
  28: 0     # electric-box
  29: 0     # table
  30: 0     # chair
  31: 0     # bench
  32: 0     # other-object
learning_map_inv:
  0: 0
  1: 1
  2: 5
  3: 6
  4: 3
  5: 7
  6: 12
  7: 16
  8: 17
  9: 8
  10: 10
  11: 9
  12: 11
  13: 18
  14: 26
  15: 20
  16: 21
  17: 22
  18: 24
  19: 23
class_names: [car, bicycle, motorcycle, truck, other-vehicle, person, bicyclist, motorcyclist, road, parking, sidewalk, other-ground, building, fence, vegetation, trunk, terrain, pole, traffic-sign]
