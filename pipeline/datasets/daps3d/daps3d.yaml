# DAPS-3D's learning map: SemanticKITTI raw ids onto 4 navigation classes, 0 = ignore.
dataset: daps3d
source: >-
  subake/DAPS3D @ a1e6552f31, cfgs/label_params.yml (learning_map, learning_map_inv; VERIFIED) with the
  class names of its README / DATASET.md (/work/shared/DATASETS.md section 8). The raw ids are
  SemanticKITTI's; DAPS-1's own files hold only 0, 10, 30, 40, 50 (inferred from label_params.yml's
  content, UNVERIFIED), the map covers every SemanticKITTI id as the authors' does.
labels:
  0: unlabeled
  1: outlier
  10: car
  11: bicycle
  13: bus
  15: motorcycle
  16: on-rails
  18: truck
  20: other-vehicle
  30: person
  31: bicyclist
  32: motorcyclist
  40: road
  44: parking
  48: sidewalk
  49: other-ground
  50: building
  51: fence
  52: other-structure
  60: lane-marking
  70: vegetation
  71: trunk
  72: terrain
  80: pole
  81: traffic-sign
  99: other-object
  252: moving-car
  253: moving-bicyclist
  254: moving-person
  255: moving-motorcyclist
  256: moving-on-rails
  257: moving-bus
  258: moving-truck
  259: moving-other-vehicle
learning_map:
  0: 0
  1: 0
  10: 1
  11: 1
  13: 1
  15: 1
  16: 1
  18: 1
  20: 1
  30: 2
  31: 2
  32: 2
  40: 3
  44: 3
  48: 3
  49: 3
  50: 4
  51: 4
  52: 0
  60: 3
  70: 4
  71: 4
  72: 3
  80: 4
  81: 4
  99: 0
  252: 1
  253: 2
  254: 2
  255: 2
  256: 1
  257: 1
  258: 1
  259: 1
learning_map_inv:
  0: 0
  1: 10
  2: 30
  3: 40
  4: 50
class_names: [vehicle, human, surface, obstacle]
