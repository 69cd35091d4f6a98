# YCB-Video class table: id, name (a ROS topic token), model file, rotational symmetry.
# Paths are relative to the package share directory (or the source tree root).
# Symmetric objects are scored with ADD-S (the YCB-Video convention of PoseCNN).
dataset: ycbv
points_file: data/ycbv/object_models.npz
classes:
  - {id: 0, name: master_chef_can, model: data/ycbv/meshes/002_master_chef_can.ply, symmetric: false}
  - {id: 1, name: cracker_box, model: data/ycbv/meshes/003_cracker_box.ply, symmetric: false}
  - {id: 2, name: sugar_box, model: data/ycbv/meshes/004_sugar_box.ply, symmetric: false}
  - {id: 3, name: tomato_soup_can, model: data/ycbv/meshes/005_tomato_soup_can.ply, symmetric: false}
  - {id: 4, name: mustard_bottle, model: data/ycbv/meshes/006_mustard_bottle.ply, symmetric: false}
  - {id: 5, name: tuna_fish_can, model: data/ycbv/meshes/007_tuna_fish_can.ply, symmetric: false}
  - {id: 6, name: pudding_box, model: data/ycbv/meshes/008_pudding_box.ply, symmetric: false}
  - {id: 7, name: gelatin_box, model: data/ycbv/meshes/009_gelatin_box.ply, symmetric: false}
  - {id: 8, name: potted_meat_can, model: data/ycbv/meshes/010_potted_meat_can.ply, symmetric: false}
  - {id: 9, name: banana, model: data/ycbv/meshes/011_banana.ply, symmetric: false}
  - {id: 10, name: pitcher_base, model: data/ycbv/meshes/019_pitcher_base.ply, symmetric: false}
  - {id: 11, name: bleach_cleanser, model: data/ycbv/meshes/021_bleach_cleanser.ply, symmetric: false}
  - {id: 12, name: bowl, model: data/ycbv/meshes/024_bowl.ply, symmetric: true}
  - {id: 13, name: mug, model: data/ycbv/meshes/025_mug.ply, symmetric: false}
  - {id: 14, name: power_drill, model: data/ycbv/meshes/035_power_drill.ply, symmetric: false}
  - {id: 15, name: wood_block, model: data/ycbv/meshes/036_wood_block.ply, symmetric: true}
  - {id: 16, name: scissors, model: data/ycbv/meshes/037_scissors.ply, symmetric: false}
  - {id: 17, name: large_marker, model: data/ycbv/meshes/040_large_marker.ply, symmetric: false}
  - {id: 18, name: large_clamp, model: data/ycbv/meshes/051_large_clamp.ply, symmetric: true}
  - {id: 19, name: extra_large_clamp, model: data/ycbv/meshes/052_extra_large_clamp.ply, symmetric: true}
  - {id: 20, name: foam_brick, model: data/ycbv/meshes/061_foam_brick.ply, symmetric: true}
