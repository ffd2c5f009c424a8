"""Every TensorDict key navidiff reads or writes, defined once.

YAML never spells a key; modules import these constants.
"""
from __future__ import annotations

# --- environment observation (CrowdNavEnv) -------------------------------------------------------
ROBOT_STATE = "robot_state"  # (B, 9) [px, py, vx, vy, radius, gx, gy, v_pref, theta], world frame
AGENTS = "agents"  # (B, N_max, 5) [px, py, vx, vy, radius] of humans + static obstacles
AGENT_MASK = "agent_mask"  # (B, N_max) bool, True for a real (non-padded) agent
AGENT_IS_STATIC = "agent_is_static"  # (B, N_max) bool, True for a static obstacle

# --- transforms ----------------------------------------------------------------------------------
ROBOT_RC = "robot_rc"  # (B, 9) robot state in the robot-centric frame (see envs/transforms.py)
AGENTS_RC = "agents_rc"  # (B, N_max, 7) other agents in the robot-centric frame
HIST = "hist"  # sub-TensorDict holding the last T frames: ("hist", key) -> (B, T, ...)

# --- env bookkeeping written every step ----------------------------------------------------------
ACTION = "action"  # (B, 2) robot command (vx, vy) holonomic or (v, omega) unicycle
REWARD = "reward"  # (B, 1)
ENV_REWARD = "env_reward"  # (B, 1) under "next": the env's reward, kept by RLHF when "reward" is relabelled
DONE = "done"  # (B, 1) bool
TERMINATED = "terminated"  # (B, 1) bool
TRUNCATED = "truncated"  # (B, 1) bool
EVENT = "event"  # (B,) int64, one of EVENT_* below
D_MIN = "d_min"  # (B,) minimum robot-human boundary distance over the step (swept)
STEP_COUNT = "step_count"  # (B,) int64 control steps since reset
RESET = "_reset"  # (B, 1) bool partial-reset mask (torchrl convention)
NEXT = "next"

# --- event codes ---------------------------------------------------------------------------------
EVENT_RUNNING = 0
EVENT_SUCCESS = 1
EVENT_COLLISION = 2
EVENT_TIMEOUT = 3
EVENT_NAMES = ("running", "success", "collision", "timeout")

# --- models (navidiff.models) --------------------------------------------------------------------
AGENT_FEAT = "agent_feat"  # (B, N+1, d) encoder features per agent, robot first (row 0); padded agents 0
ROBOT_FEAT = "robot_feat"  # (B, d) encoder feature of the robot, input of the actor head
LOC = "loc"  # (B, 2) pre-tanh location of the Gaussian policy head
SCALE = "scale"  # (B, 2) pre-tanh standard deviation of the Gaussian policy head
ACTION_LOG_PROB = "action_log_prob"  # (B,) log-prob of ACTION under the policy (tensordict 0.15 default name)
STATE_VALUE = "state_value"  # (B, 1) critic output V(s)
# --- preferences and the condition I_C (env + navidiff.models.condition) --------------------------
PREFERENCE = "preference"  # (B, 3) per-episode [social_distance m, passing_side -1/0/+1, speed_fraction]
COND = "cond"  # (B, c) I_C: preference + pooled static-obstacle features (ConditionEncoder)
# --- port-Hamiltonian layer (navidiff.models.port_hamiltonian) ------------------------------------
PH_ACTION = "ph_action"  # (B, 2) a_PH = clip_norm(v_r + T u, speed_fraction * v_pref), robot-centric frame
PH_FORCE = "ph_force"  # (B, 2) IDA-PBC robot command u
PH_ENERGY = "ph_energy"  # (B,) learned Hamiltonian H(x) at the current state
PH_R = "ph_R"  # (B, 4M, 4M) dissipation matrix (debug=True only; M = N + 1 agents, robot first)
PH_J = "ph_J"  # (B, 4M, 4M) interconnection matrix (debug=True only)
PH_GRAD_H = "ph_grad_H"  # (B, M, 4) dH/dx per agent [dq, dp] (debug=True only)
# --- leapfrog diffusion head and mixture policy (navidiff.models.diffusion / mixture) --------------
CAND_ACTIONS = "cand_actions"  # (B, K, 2) pre-tanh locations of the K candidate actions (mixture components)
ANCHOR_LOC = "anchor_loc"  # (B, [K,] 2) the pre-trained actor's tanh(component locations) on a frame (SAC actor anchor)
LED_MU = "led_mu"  # (B, 2) initializer mean (pre-tanh)
LED_LOGVAR = "led_logvar"  # (B, 1) initializer log-variance
# --- value learning with a one-step lookahead (navidiff.models.lookahead / value, algo=value) ------
ACTION_INDEX = "action_index"  # (B,) int64 index of ACTION in the discrete action set (CrowdNav's 81 actions)
ACTION_VALUES = "action_values"  # (B, A) one-step lookahead values R(s, a) + gamma^(dt v_pref) V(s'_a)
VALUE_TARGET = "value_target"  # (B, 1) regression target of V(s): Monte-Carlo return (IL) or TD(0) target (RL)
