# @package _global_
# Table 1: gait-material runs over a grid of end meshes x resolution switches.
defaults:
  - override /scheme: gait_material
experiment:
  name: resolution_scaling
