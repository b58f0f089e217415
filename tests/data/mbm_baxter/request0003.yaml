start_state:
  multi_dof_joint_state:
    twist: []
    transforms: [{rotation: [0, 0, 0, 1], translation: [0, 0, 0]}]
    wrench: []
    joint_names: [virtual_joint]
  joint_state:
    position: [0, -0.00345146, 0.0118884, 0.00421845, 1.39861, 0.0145728, 0.238918, 0.0007669899999999999, 0.05, -0.05, 0.00115049, 0.0145728, 0.00230097, 1.41586, -0.00115049, 0.253107, -0.18868, 0.05, -0.05]
    name: [head_pan, left_s0, left_s1, left_e0, left_e1, left_w0, left_w1, left_w2, l_gripper_l_finger_joint, l_gripper_r_finger_joint, right_s0, right_s1, right_e0, right_e1, right_w0, right_w1, right_w2, r_gripper_l_finger_joint, r_gripper_r_finger_joint]
allowed_planning_time: 60
num_planning_attempts: 2
max_velocity_scaling_factor: 0
max_acceleration_scaling_factor: 0
workspace_parameters:
  max_corner: [1, 1, 1]
  header:
    frame_id: ""
  min_corner: [-1, -1, -1]
goal_constraints:
  - joint_constraints:
      - joint_name: left_s0
        position: -0.826892243127088
      - position: -1.16840373571487
        joint_name: left_s1
      - joint_name: left_e0
        position: 0.1234078690189397
      - joint_name: left_e1
        position: 1.973664782948249
      - joint_name: left_w0
        position: 0.08775167644024078
      - position: -0.8066106798606091
        joint_name: left_w1
      - position: -0.1083248571720993
        joint_name: left_w2
      - position: 0.3500558319236586
        joint_name: right_s0
      - joint_name: right_s1
        position: 1.046727370525462
      - joint_name: right_e0
        position: 1.921491621502714
      - joint_name: right_e1
        position: 1.48174946969909
      - joint_name: right_w0
        position: -0.9903782059895679
      - joint_name: right_w1
        position: -0.7977948789754794
      - position: -1.694910168351006
        joint_name: right_w2
planner_id: RRTConnectkConfigDefault
group_name: both_arms