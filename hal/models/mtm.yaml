# da Vinci Research Kit Master Tool Manipulator, right (MTMR), Classic.
#
# Kinematics: SPEC §7 verbatim (as in the dVRK's mtm.json): standard DH,
#   A_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i),  theta_i = q_i + offset_i.
# Units: lengths [m], angles [rad], ftmax [N m], damping [N m s/rad],
#   coulomb_friction [N m], armature (reflected rotor inertia) [kg m^2].
# Link inertial parameters: mass [kg], com [m] in DH frame i (the frame at the distal end of
#   link i), inertia [kg m^2] about the com, DH-frame-i axes, as [ixx, iyy, izz, ixy, ixz, iyz].
#
# NOT IDENTIFIED: no official link masses exist for the Classic MTM. The masses, centres of
# mass, inertias, damping, friction and armature below are plausible guesses: light aluminium
# links of the listed lengths, rod/box inertias, and the counterweights of the real arm lumped
# into the upper arm and forearm (their coms sit near the shoulder and the elbow), so that
# gravity needs at most ~82 % of ftmax at shoulder_pitch, ~55 % at elbow_pitch and < 15 % at
# the wrist anywhere in the joint limits. Replace them with identified values (e.g.
# Fontanelli et al. 2017, Wang et al. RA-L 2019) for a real robot.
# The tool frame is DH frame 7 (no tool offset).
name: MTMR
convention: standard
parameters_source: plausible guesses (not identified), see the header of mtm.yaml
tool_rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
tool_translation: [0.0, 0.0, 0.0]
joints:
  - {name: outer_yaw, type: revolute, alpha: 1.5708, a: 0.0, d: 0.0, offset: -1.5708,
     qmin: -1.13446, qmax: 0.698132, ftmax: 1.86083,
     damping: 0.02, coulomb_friction: 0.04, armature: 0.004,
     # yaw bracket carrying the shoulder motors; y1 is the yaw axis (z0, vertical)
     link: {mass: 0.9, com: [0.0, 0.04, 0.0], inertia: [0.004, 0.003, 0.004, 0.0, 0.0, 0.0]}}
  - {name: shoulder_pitch, type: revolute, alpha: 0.0, a: 0.2794, d: 0.0, offset: -1.5708,
     qmin: -0.31416, qmax: 1.13446, ftmax: 3.21662,
     damping: 0.02, coulomb_friction: 0.04, armature: 0.004,
     # upper arm, 0.2794 m along x2 ending at the elbow (frame 2 origin); com near the shoulder
     link: {mass: 0.45, com: [-0.22, 0.0, 0.0], inertia: [0.0001, 0.0030, 0.0030, 0.0, 0.0, 0.0]}}
  - {name: elbow_pitch, type: revolute, alpha: -1.5708, a: 0.3645, d: 0.0, offset: 1.5708,
     qmin: -0.872665, qmax: 0.610865, ftmax: 1.95978,
     damping: 0.015, coulomb_friction: 0.03, armature: 0.002,
     # forearm, 0.3645 m along x3 to the wrist platform axis; counterweighted, com near the elbow
     link: {mass: 0.35, com: [-0.33, 0.0, 0.0], inertia: [0.00006, 0.0039, 0.0039, 0.0, 0.0, 0.0]}}
  - {name: wrist_platform, type: revolute, alpha: 1.5708, a: 0.0, d: 0.1506, offset: 0.0,
     qmin: -1.6580, qmax: 3.5779, ftmax: 0.30901,
     damping: 0.005, coulomb_friction: 0.008, armature: 0.0002,
     # L bracket of 0.1506 m along -y4 (= -z3) from the wrist centre
     link: {mass: 0.12, com: [0.0, -0.075, 0.0], inertia: [0.00023, 0.00002, 0.00023, 0.0, 0.0, 0.0]}}
  - {name: wrist_pitch, type: revolute, alpha: -1.5708, a: 0.0, d: 0.0, offset: 0.0,
     qmin: -1.6580, qmax: 3.2288, ftmax: 0.09684,
     damping: 0.002, coulomb_friction: 0.004, armature: 0.00005,
     link: {mass: 0.06, com: [0.0, 0.0, 0.02], inertia: [0.00004, 0.00004, 0.00003, 0.0, 0.0, 0.0]}}
  - {name: wrist_yaw, type: revolute, alpha: 1.5708, a: 0.0, d: 0.0, offset: -1.5708,
     qmin: -0.785398, qmax: 0.785398, ftmax: 0.09684,
     damping: 0.002, coulomb_friction: 0.004, armature: 0.00005,
     link: {mass: 0.04, com: [0.0, 0.0, 0.01], inertia: [0.00002, 0.00002, 0.000015, 0.0, 0.0, 0.0]}}
  - {name: wrist_roll, type: revolute, alpha: 0.0, a: 0.0, d: 0.0, offset: 1.5708,
     qmin: -8.37758, qmax: 7.85398, ftmax: 0.02288,
     damping: 0.0005, coulomb_friction: 0.001, armature: 0.00001,
     # handle, balanced on the roll axis z7 (a small radial offset makes roll sensitive to g)
     link: {mass: 0.03, com: [0.001, 0.0, 0.01], inertia: [0.00001, 0.00001, 0.000005, 0.0, 0.0, 0.0]}}
