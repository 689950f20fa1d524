# SemanticSTF's learning map (DATASETS.md section 6): xiaoaoran/SemanticSTF PointDR
# core/datasets/semantic_stf.py maps raw 1..19 to train ids 0..18 and 0 (unlabeled), 20 (invalid) to
# ignore 255; written in SemanticKITTI's form, class k here is raw id k, 0 = ignore. The label file's
# int32 is the id as a whole (no 16-bit mask): a value above 20 is outside this map.
dataset: semanticstf
source: "xiaoaoran/SemanticSTF @ f0ebcb23f2 PointDR/core/datasets/semantic_stf.py (raw ids, map) and PointDR/configs/*/default.yaml (19 classes, ignore 255); VERIFIED"
labels:
  0: unlabeled
  1: car
  2: bicycle
  3: motorcycle
  4: truck
  5: other-vehicle
  6: person
  7: bicyclist
  8: motorcyclist
  9: road
  10: parking
  11: sidewalk
  12: other-ground
  13: building
  14: fence
  15: vegetation
  16: trunk
  17: terrain
  18: pole
  19: traffic-sign
  20: invalid
learning_map:
  0: 0
  1: 1
  2: 2
  3: 3
  4: 4
  5: 5
  6: 6
  7: 7
  8: 8
  9: 9
  10: 10
  11: 11
  12: 12
  13: 13
  14: 14
  15: 15
  16: 16
  17: 17
  18: 18
  19: 19
  20: 0
learning_map_inv:
  0: 0
  1: 1
  2: 2
  3: 3
  4: 4
  5: 5
  6: 6
  7: 7
  8: 8
  9: 9
  10: 10
  11: 11
  12: 12
  13: 13
  14: 14
  15: 15
  16: 16
  17: 17
  18: 18
  19: 19
