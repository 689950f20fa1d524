# RELLIS-3D's official LiDAR learning map (Ouster OS1-64 labels): 14 classes, 0 = ignore.
dataset: rellis3d
source: >-
  unmannedlab/RELLIS-3D @ c17a118fca, benchmarks/SalsaNext/train/tasks/semantic/config/labels/rellis.yaml
  (labels, learning_map, learning_map_inv; VERIFIED, /work/shared/DATASETS.md section 4). Only 0 is
  ignored: the yaml's learning_ignore comments are mislabelled. Whether Seal used this map or all 20 raw
  ids is UNVERIFIED; give another map with dataset.label_config=FILE.yaml.
labels:
  0: void
  1: dirt
  3: grass
  4: tree
  5: pole
  6: water
  7: sky
  8: vehicle
  9: object
  10: asphalt
  12: building
  15: log
  17: person
  18: fence
  19: bush
  23: concrete
  27: barrier
  31: puddle
  33: mud
  34: rubble
learning_map:
  0: 0      # void
  1: 0      # dirt (no annotated points)
  3: 1      # grass
  4: 2      # tree
  5: 3      # pole
  6: 4      # water
  7: 0      # sky (no annotated points)
  8: 5      # vehicle
  9: 0      # object
  10: 0     # asphalt
  12: 0     # building
  15: 6     # log
  17: 7     # person
  18: 8     # fence
  19: 9     # bush
  23: 10    # concrete
  27: 11    # barrier
  31: 12    # puddle
  33: 13    # mud
  34: 14    # rubble
learning_map_inv:
  0: 0
  1: 3
  2: 4
  3: 5
  4: 6
  5: 8
  6: 15
  7: 17
  8: 18
  9: 19
  10: 23
  11: 27
  12: 31
  13: 33
  14: 34
