# Synth4D's learning map: CARLA semantic tags onto GIPSO's 7 common classes, 0 = ignore.
dataset: synth4d
source: >-
  saltoricristiano/gipso-sfouda @ c3ffcbe831, utils/_resources/synthetic.yaml (= LiDOG
  synth4d2common.yaml; labels and learning_map VERIFIED, /work/shared/DATASETS.md section 9). Their
  classes 0..6 are ours 1..7 and their ignore -1 is our 0. Their learning_map_inv is wrong (0 -> 1,
  5 -> 1); ours maps each class to a tag of that class. Class names: GIPSO's class2names.
labels:
  0: noise
  1: building
  2: fences
  3: other
  4: pedestrian
  5: pole
  6: roadlines
  7: road
  8: sidewalk
  9: vegetation
  10: vehicle
  11: wall
  12: trafficsign
  13: sky
  14: ground
  15: bridge
  16: railtrack
  17: guardrail
  18: trafficlight
  19: static
  20: dynamic
  21: water
  22: terrain
learning_map:
  0: 0
  1: 6
  2: 6
  3: 0
  4: 2
  5: 6
  6: 3
  7: 3
  8: 4
  9: 7
  10: 1
  11: 6
  12: 6
  13: 0
  14: 0
  15: 6
  16: 6
  17: 6
  18: 0
  19: 0
  20: 0
  21: 0
  22: 5
learning_map_inv:
  0: 0
  1: 10
  2: 4
  3: 7
  4: 8
  5: 22
  6: 1
  7: 9
class_names: [vehicle, pedestrian, road, sidewalk, terrain, manmade, vegetation]
