# da Vinci Research Kit Patient Side Manipulator, Classic, with Large Needle Driver 400006.
#
# Kinematics: SPEC §7 verbatim (as in the dVRK's psm-large-needle-driver.json): modified DH,
#   A_i = Rx(alpha_i) Tx(a_i) Rz(theta_i) Tz(d_i),
#   revolute: theta_i = q_i + offset_i; prismatic (insertion): d_i = q_i + offset_i (+ d_i = 0).
# The base frame origin is the remote centre of motion (RCM, the trocar point); at q = 0 the
# shaft points along -z of the base frame. Tool frame = DH frame 6 · tool_rotation.
# Units: lengths [m], angles [rad]; for the revolute joints ftmax [N m], damping [N m s/rad],
#   coulomb_friction [N m], armature [kg m^2]; for the insertion joint ftmax [N],
#   damping [N s/m], coulomb_friction [N], armature (reflected mass) [kg].
# Link inertial parameters: mass [kg], com [m] in DH frame i (modified DH: the frame of joint
#   i), inertia [kg m^2] about the com, DH-frame-i axes, as [ixx, iyy, izz, ixy, ixz, iyz].
#
# NOT IDENTIFIED: the official dVRK files carry no masses. The values below are plausible,
# in the spirit of Wang et al. RA-L 2019 (identified Classic PSM) but LUMPED onto the 6 serial
# DH links: the parallelogram links, counterweight and instrument body are folded into links
# 1-3, so the arm is near gravity-balanced about the RCM as the real PSM is; the instrument is
# light (shaft 0.08 kg, wrist 0.01 kg per link). Replace them with identified values.
name: PSM
convention: modified
parameters_source: plausible lumped values in the spirit of Wang et al. RA-L 2019, see psm.yaml
tool_rotation: [[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]]
tool_translation: [0.0, 0.0, 0.0]
jaw: {qmin: -0.698132, qmax: 1.39626}
# dVRK 2.x consoles publish the PSM's joints under these names (dvrk_model psm.urdf.xacro).
console_joint_names: [outer_yaw, outer_pitch, outer_insertion, outer_roll, outer_wrist_pitch,
                      outer_wrist_yaw]
joints:
  - {name: yaw, type: revolute, alpha: 1.5708, a: 0.0, d: 0.0, offset: 1.5708,
     qmin: -1.588, qmax: 1.588, ftmax: 3.316101,
     damping: 0.05, coulomb_friction: 0.1, armature: 0.03,
     # yaw frame of the RCM mechanism, extending 0.3 m back along the yaw axis z1
     link: {mass: 1.5, com: [0.02, 0.0, -0.30], inertia: [0.02, 0.02, 0.004, 0.0, 0.0, 0.0]}}
  - {name: pitch, type: revolute, alpha: -1.5708, a: 0.0, d: 0.0, offset: -1.5708,
     qmin: -0.925025, qmax: 0.925025, ftmax: 3.316101,
     damping: 0.05, coulomb_friction: 0.1, armature: 0.03,
     # parallelogram and counterweight, lumped; nearly balanced about the pitch axis z2
     link: {mass: 1.0, com: [0.0, 0.03, -0.05], inertia: [0.012, 0.003, 0.012, 0.0, 0.0, 0.0]}}
  - {name: insertion, type: prismatic, alpha: 1.5708, a: 0.0, d: 0.0, offset: -0.4318,
     qmin: 0.0, qmax: 0.24, ftmax: 9.877926,
     damping: 0.5, coulomb_friction: 0.3, armature: 0.2,
     # insertion carriage and instrument housing at the back end of the shaft (frame 3)
     link: {mass: 0.3, com: [0.0, 0.02, 0.02], inertia: [0.00025, 0.00025, 0.00015, 0.0, 0.0, 0.0]}}
  - {name: roll, type: revolute, alpha: 0.0, a: 0.0, d: 0.4162, offset: 0.0,
     qmin: -4.53786, qmax: 4.53786, ftmax: 0.33,
     damping: 0.002, coulomb_friction: 0.005, armature: 0.0002,
     # instrument shaft, 0.4162 m along -z4 from the wrist, on the roll axis
     link: {mass: 0.08, com: [0.0, 0.0, -0.2], inertia: [0.00115, 0.00115, 0.0000007, 0.0, 0.0, 0.0]}}
  - {name: wrist_pitch, type: revolute, alpha: -1.5708, a: 0.0, d: 0.0, offset: -1.5708,
     qmin: -1.39626, qmax: 1.39626, ftmax: 0.25,
     damping: 0.001, coulomb_friction: 0.005, armature: 0.0001,
     # clevis, 0.0091 m along x5 to the wrist yaw axis
     link: {mass: 0.01, com: [0.0045, 0.0, 0.0], inertia: [0.0000001, 0.0000002, 0.0000002, 0.0, 0.0, 0.0]}}
  - {name: wrist_yaw, type: revolute, alpha: -1.5708, a: 0.0091, d: 0.0, offset: -1.5708,
     qmin: -1.39626, qmax: 1.39626, ftmax: 0.20,
     damping: 0.001, coulomb_friction: 0.005, armature: 0.0001,
     # jaws (one body), about 1 cm long along y6 (the tool z axis)
     link: {mass: 0.01, com: [0.0, 0.005, 0.0], inertia: [0.00000012, 0.00000004, 0.00000012, 0.0, 0.0, 0.0]}}
