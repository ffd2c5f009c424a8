# Language commands -> goal and I_C preference (navidiff.language; docs/language.md).
_target_: navidiff.language.backend.make_parser  # builder, called as make_parser(cfg.language)
backend: rules  # rules: built-in rule parser, no network | chat: an OpenAI-compatible endpoint (opt-in)
places: conf/language/places.yaml  # named-places YAML; relative paths resolve against the repo root; null = none
v_pref: 1.0  # m/s, the robot's preferred speed (env.robot.v_pref), turns "at 0.6 m/s" into a fraction
max_goal_distance: 100.0  # m, the arena of the rule parser: a coordinate goal with |x| or |y| beyond it is refused
chat:  # used only with backend=chat
  url: null  # base URL ending in /v1, e.g. http://127.0.0.1:8000/v1; POST {url}/chat/completions
  model: null  # model name the endpoint serves
  timeout: 10.0  # s, per request; a slower reply is an error naming the URL and this value
  api_key_env: null  # name of the environment variable holding the API key (sent as a Bearer token); null = none
