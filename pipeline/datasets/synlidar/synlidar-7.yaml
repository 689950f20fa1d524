# GIPSO's 7-class map of SynLiDAR (the classes Synth4D shares): 0 = ignore.
dataset: synlidar
source: >-
  saltoricristiano/gipso-sfouda @ c3ffcbe831, utils/_resources/synlidar.yaml (VERIFIED,
  /work/shared/DATASETS.md section 7): their classes 0..6 are ours 1..7, their ignore -1 is our 0.
  Their learning_map_inv is wrong for vegetation (6 -> 10, parking); ours maps 7 -> 20.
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
  2: 1     # pick-up
  3: 0     # truck
  4: 0     # bus
  5: 0     # bicycle
  6: 0     # motorcycle
  7: 0     # other-vehicle
  8: 3     # road
  9: 4     # sidewalk
  10: 3     # parking
  11: 0     # other-ground
  12: 2     # female
  13: 2     # male
  14: 2     # kid
  15: 2     # crowd
  16: 0     # bicyclist
  17: 0     # motorcyclist
  18: 6     # building
  19: 0     # other-structure
  20: 7     # vegetation
  21: 7     # trunk
  22: 5     # terrain
  23: 6     # traffic-sign
  24: 6     # pole
  25: 0     # traffic-cone
  26: 6     # fence
  27: 0     # garbage-can
  28: 0     # electric-box
  29: 0     # table
  30: 0     # chair
  31: 0     # bench
  32: 0     # other-object
learning_map_inv:
  0: 0
  1: 1
  2: 12
  3: 8
  4: 9
  5: 22
  6: 18
  7: 20
class_names: [vehicle, pedestrian, road, sidewalk, terrain, manmade, vegetation]
