# YCB-Video class table: id, name (a ROS topic token), model file, rotational symmetry.
# Paths are relative to the package share directory (or the source tree root).
# Symmetric objects are scored with ADD-S (the YCB-Video convention of PoseCNN).
# symmetries_continuous / symmetries_discrete (BOP models_info.json form: axis + offset in
# mm; row-major 4x4 transforms, translation in mm, identity not listed) are the geometric
# symmetries of the model points, used by the symmetry-aware rotation loss and error. Each
# was verified on data/ycbv/object_models.npz (test_recipes.py checks it): the transformed
# points lie closer than the mean point spacing of the model to it (discrete: a group closure
# of 180/90-degree turns about the bounding-box centre; continuous axes through the origin).
# Texture is ignored: depth cannot see it.
dataset: ycbv
points_file: data/ycbv/object_models.npz
classes:
  - {id: 0, name: master_chef_can, model: data/ycbv/meshes/002_master_chef_can.ply, symmetric: false, symmetries_continuous: [{axis: [0, 0, 1], offset: [0, 0, 0]}], symmetries_discrete: [[1, 0, 0, 0, 0, -1, -0, 0.884164, 0, 0, -1, -7.20747, 0, 0, 0, 1]]}
  - {id: 1, name: cracker_box, model: data/ycbv/meshes/003_cracker_box.ply, symmetric: false, symmetries_discrete: [[1, 0, 0, 0, 0, -1, -0, -3.48757, 0, 0, -1, -9.73114, 0, 0, 0, 1], [-1, 0, 0, -1.20011, 0, 1, 0, 0, -0, 0, -1, -9.73114, 0, 0, 0, 1], [-1, 0, 0, -1.20011, 0, -1, 0, -3.48757, 0, 0, 1, 0, 0, 0, 0, 1]]}
  - {id: 2, name: sugar_box, model: data/ycbv/meshes/004_sugar_box.ply, symmetric: false, symmetries_discrete: [[1, 0, 0, 0, 0, -1, -0, -2.93757, 0, 0, -1, -8.72283, 0, 0, 0, 1], [-1, 0, 0, 2.18594, 0, 1, 0, 0, -0, 0, -1, -8.72283, 0, 0, 0, 1], [-1, 0, 0, 2.18594, 0, -1, 0, -2.93757, 0, 0, 1, 0, 0, 0, 0, 1]]}
  - {id: 3, name: tomato_soup_can, model: data/ycbv/meshes/005_tomato_soup_can.ply, symmetric: false, symmetries_continuous: [{axis: [0, 0, 1], offset: [0, 0, 0]}], symmetries_discrete: [[1, 0, 0, 0, 0, -1, -0, 3.1508, 0, 0, -1, -16.6687, 0, 0, 0, 1]]}
  - {id: 4, name: mustard_bottle, model: data/ycbv/meshes/006_mustard_bottle.ply, symmetric: false, symmetries_discrete: [[-1, -0, 0, -2.82639, 0, -1, 0, -4.81828, 0, 0, 1, 0, 0, 0, 0, 1]]}
  - {id: 5, name: tuna_fish_can, model: data/ycbv/meshes/007_tuna_fish_can.ply, symmetric: false, symmetries_continuous: [{axis: [0, 0, 1], offset: [0, 0, 0]}], symmetries_discrete: [[1, 0, 0, 0, 0, -1, -0, -0.58759, 0, 0, -1, -9.1092, 0, 0, 0, 1]]}
  - {id: 6, name: pudding_box, model: data/ycbv/meshes/008_pudding_box.ply, symmetric: false, symmetries_discrete: [[-1, -0, 0, -2.69293, 0, -1, 0, 6.79133, 0, 0, 1, 0, 0, 0, 0, 1]]}
  - {id: 7, name: gelatin_box, model: data/ycbv/meshes/009_gelatin_box.ply, symmetric: false, symmetries_discrete: [[-1, -0, 0, -2.9977, 0, -1, 0, 1.25315, 0, 0, 1, 0, 0, 0, 0, 1]]}
  - {id: 8, name: potted_meat_can, model: data/ycbv/meshes/010_potted_meat_can.ply, symmetric: false, symmetries_discrete: [[1, 0, 0, 0, 0, -1, -0, -1.50737, 0, 0, -1, -16.3627, 0, 0, 0, 1], [-1, 0, 0, -4.44888, 0, 1, 0, 0, -0, 0, -1, -16.3627, 0, 0, 0, 1], [-1, 0, 0, -4.44888, 0, -1, 0, -1.50737, 0, 0, 1, 0, 0, 0, 0, 1]]}
  - {id: 9, name: banana, model: data/ycbv/meshes/011_banana.ply, symmetric: false}
  - {id: 10, name: pitcher_base, model: data/ycbv/meshes/019_pitcher_base.ply, symmetric: false}
  - {id: 11, name: bleach_cleanser, model: data/ycbv/meshes/021_bleach_cleanser.ply, symmetric: false}
  - {id: 12, name: bowl, model: data/ycbv/meshes/024_bowl.ply, symmetric: true, symmetries_continuous: [{axis: [0, 0, 1], offset: [0, 0, 0]}]}
  - {id: 13, name: mug, model: data/ycbv/meshes/025_mug.ply, symmetric: false}
  - {id: 14, name: power_drill, model: data/ycbv/meshes/035_power_drill.ply, symmetric: false}
  - {id: 15, name: wood_block, model: data/ycbv/meshes/036_wood_block.ply, symmetric: true, symmetries_discrete: [[0, -1, 0, 1.26214, 1, 0, 0, 3.8614, 0, 0, 1, 0, 0, 0, 0, 1], [-1, -0, 0, -2.59927, 0, -1, 0, 5.12354, 0, 0, 1, 0, 0, 0, 0, 1], [-0, 1, 0, -3.8614, -1, -0, 0, 1.26214, 0, 0, 1, 0, 0, 0, 0, 1]]}
  - {id: 16, name: scissors, model: data/ycbv/meshes/037_scissors.ply, symmetric: false}
  - {id: 17, name: large_marker, model: data/ycbv/meshes/040_large_marker.ply, symmetric: false, symmetries_continuous: [{axis: [0, 1, 0], offset: [0, 0, 0]}]}
  - {id: 18, name: large_clamp, model: data/ycbv/meshes/051_large_clamp.ply, symmetric: true}
  - {id: 19, name: extra_large_clamp, model: data/ycbv/meshes/052_extra_large_clamp.ply, symmetric: true}
  - {id: 20, name: foam_brick, model: data/ycbv/meshes/061_foam_brick.ply, symmetric: true, symmetries_discrete: [[0, 0, 1, -8.21448, 0, 1, 0, 0, -1, 0, 0, 8.24034, 0, 0, 0, 1], [1, 0, 0, 0, 0, -1, -0, 0.208728, 0, 0, -1, 16.4548, 0, 0, 0, 1], [-1, 0, 0, 0.0258666, 0, 1, 0, 0, -0, 0, -1, 16.4548, 0, 0, 0, 1], [0, 0, -1, 8.24034, 0, -1, -0, 0.208728, -1, 0, 0, 8.24034, 0, 0, 0, 1], [0, 0, 1, -8.21448, 0, -1, 0, 0.208728, 1, 0, -0, 8.21448, 0, 0, 0, 1], [-0, 0, -1, 8.24034, 0, 1, 0, 0, 1, 0, -0, 8.21448, 0, 0, 0, 1], [-1, 0, 0, 0.0258666, 0, -1, -0, 0.208728, 0, -0, 1, 0, 0, 0, 0, 1]]}
