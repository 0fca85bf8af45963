# @package _global_
# Fig. 17: fitness of every developmental stage of the best grammar, normalised at the limit.
defaults:
  - override /scheme: developmental
experiment:
  name: dev_trajectory
