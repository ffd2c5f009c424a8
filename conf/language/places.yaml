# Named places of the language parser (navidiff.language.parser.load_places; docs/language.md).
# Not a Hydra option: a data file named by language.places in default.yaml.
# Points are (x, y) in metres, world frame, inside the default 9 m circle-crossing arena
# (the robot starts near (0, -9) and is sent to (0, 9) by the scenario).
places:  # name -> [x, y], or {at: [x, y], aliases: [...]}; names match case-insensitively, _ as a space
  door: {at: [0.0, 9.0], aliases: [exit, main door]}  # the scenario's own robot goal
  start: {at: [0.0, -9.0], aliases: [entrance, home]}  # the robot's start
  kitchen: [-6.0, 4.0]  # upper left
  lobby: [0.0, 0.0]  # arena centre, where the crowd crosses
  charging_station: [6.0, -4.0]  # lower right
  window: [7.0, 3.0]  # right side
  desk: [-5.0, -5.0]  # lower left
aliases:  # extra name -> place name above
  centre: lobby  # British spelling
  center: lobby  # US spelling
  charger: charging_station  # short name
