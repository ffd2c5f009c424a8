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
