# Port-Hamiltonian layer (model_design.md section 3.5; docs/models.md): learned R (PSD), J (skew) and H(x) on the
# robot + agents of the newest frame; the robot command u comes from the IDA-PBC matching law and the stage writes
# ph_action = clip_norm(v_r + time_step * u, speed_fraction * v_pref), which anchors the actor head.
_target_: navidiff.models.factory.make_port_hamiltonian  # builder returning the PH stage
hidden: 64  # width of the pair-feature MLP and of the f_R / f_J / f_w / f_mu heads
barrier_length: 0.3  # m, length scale l of the softplus social barrier
force_scale: 10.0  # range of the softplus-scaled goal gain k_g and barrier weights w (action authority)
r0: 0.0  # drag of the open-loop double integrator (CrowdNav holonomic robots: none)
debug: false  # true also writes ph_R, ph_J, ph_grad_H (4M x 4M per step: tests and logging only)
fast: true  # robot-row pair terms + closed-form dH/dx (same numbers as autograd to float rounding, ~9x cheaper at B = 800); false: the autograd reference
side_force: 0.0  # m/s^2, strength k_side of the passing-side potential U_side = sum_n k_side |sigma| gate_n l_s softplus(-sigma c_n / l_s) (c_n: lateral offset of human n from the heading); 0 = none (the default, as before 2026-12-21; docs/models.md § Passing side)
side_length: 0.3  # m, length scale l_s of U_side's softplus
side_radius: 3.0  # m, centre distance within which a human ahead enters U_side's gate
