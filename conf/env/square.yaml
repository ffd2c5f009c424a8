# Square crossing (design.md section 4 option): the NaviSTAR setting with humans crossing a 20 m square.
defaults:  # inherit every field of env/navistar.yaml
  - navistar  # conf/env/navistar.yaml
  - _self_  # the fields below override it
scenario: square_crossing  # humans start on one side of the y axis, goals on the other
square_width: 20.0  # m, side of the crossing square
