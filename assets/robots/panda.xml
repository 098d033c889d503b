<!--
  DexDiff Studio's built-in Franka Emika Panda.
  Kinematics (body offsets and orientations), joint ranges and link inertials are the published
  Franka values as given in franka_ros / MuJoCo Menagerie (Apache-2.0); geometry is our own:
  capsules and boxes, light enough for software rendering. Arm joints are torque-actuated
  (motors, ±87 N·m joints 1-4, ±12 N·m joints 5-7) for the operational-space controller; the
  parallel-jaw gripper (0-8 cm) is position-controlled. Site `tcp` is the finger-tip centre.
-->
<mujoco model="panda">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <default class="panda">
      <joint armature="0.1" damping="1" axis="0 0 1" range="-2.8973 2.8973"/>
      <!-- Robot geoms touch the world but not each other (contype 2 & conaffinity 1 = 0). -->
      <geom contype="2" conaffinity="1" condim="3" friction="1 0.005 0.0001" rgba="0.93 0.93 0.95 1"/>
      <motor ctrlrange="-87 87"/>
      <default class="joint_ring">
        <geom rgba="0.25 0.25 0.28 1"/>
      </default>
      <default class="finger">
        <joint axis="0 1 0" type="slide" range="0 0.04" armature="0.01" damping="10"/>
        <!-- High-friction pads: the gripper must drag a box face without slipping. -->
        <geom type="box" friction="3 0.015 0.0003" rgba="0.2 0.2 0.22 1" solref="0.005 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="link0" childclass="panda">
      <inertial mass="0.629769" pos="-0.041018 -0.00014 0.049974"
        fullinertia="0.00315 0.00388 0.004285 8.2904e-7 0.00015 8.2299e-6"/>
      <geom type="cylinder" size="0.07 0.07" pos="-0.04 0 0.07"/>
      <body name="link1" pos="0 0 0.333">
        <inertial mass="4.970684" pos="0.003875 0.002081 -0.04762"
          fullinertia="0.70337 0.70661 0.0091170 -0.00013900 0.0067720 0.019169"/>
        <joint name="joint1"/>
        <geom type="capsule" size="0.06" fromto="0 0 -0.19 0 0 -0.06"/>
        <geom class="joint_ring" type="cylinder" size="0.062 0.05" pos="0 0 0"/>
        <body name="link2" quat="1 -1 0 0">
          <inertial mass="0.646926" pos="-0.003141 -0.02872 0.003495"
            fullinertia="0.0079620 2.8110e-2 2.5995e-2 -3.925e-3 1.0254e-2 7.04e-4"/>
          <joint name="joint2" range="-1.7628 1.7628"/>
          <geom type="capsule" size="0.06" fromto="0 0 0 0 -0.22 0"/>
          <body name="link3" pos="0 -0.316 0" quat="1 1 0 0">
            <joint name="joint3"/>
            <inertial mass="3.228604" pos="2.7518e-2 3.9252e-2 -6.6502e-2"
              fullinertia="3.7242e-2 3.6155e-2 1.083e-2 -4.761e-3 -1.1396e-2 -1.2805e-2"/>
            <geom type="capsule" size="0.055" fromto="0 0 -0.12 0 0 -0.03"/>
            <geom class="joint_ring" type="capsule" size="0.056" fromto="0.0825 0 -0.03 0.0825 0 0.03"/>
            <body name="link4" pos="0.0825 0 0" quat="1 1 0 0">
              <inertial mass="3.587895" pos="-5.317e-2 1.04419e-1 2.7454e-2"
                fullinertia="2.5853e-2 1.9552e-2 2.8323e-2 7.796e-3 -1.332e-3 8.641e-3"/>
              <joint name="joint4" range="-3.0718 -0.0698"/>
              <geom type="capsule" size="0.055" fromto="0 0.04 0 -0.0825 0.12 0"/>
              <body name="link5" pos="-0.0825 0.384 0" quat="1 -1 0 0">
                <inertial mass="1.225946" pos="-1.1953e-2 4.1065e-2 -3.8437e-2"
                  fullinertia="3.5549e-2 2.9474e-2 8.627e-3 -2.117e-3 -4.037e-3 2.29e-4"/>
                <joint name="joint5"/>
                <geom type="capsule" size="0.05" fromto="0 0 -0.25 0 0 -0.08"/>
                <geom type="capsule" size="0.035" fromto="0 0.07 -0.12 0 0.07 -0.02"/>
                <geom class="joint_ring" type="cylinder" size="0.052 0.04" pos="0 0 -0.01"/>
                <body name="link6" quat="1 1 0 0">
                  <inertial mass="1.666555" pos="6.0149e-2 -1.4117e-2 -1.0517e-2"
                    fullinertia="1.964e-3 4.354e-3 5.433e-3 1.09e-4 -1.158e-3 3.41e-4"/>
                  <joint name="joint6" range="-0.0175 3.7525"/>
                  <geom class="joint_ring" type="cylinder" size="0.05 0.045" pos="0 0 -0.01"/>
                  <geom type="capsule" size="0.045" fromto="0.01 0 0 0.088 0 0"/>
                  <body name="link7" pos="0.088 0 0" quat="1 1 0 0">
                    <inertial mass="7.35522e-01" pos="1.0517e-2 -4.252e-3 6.1597e-2"
                      fullinertia="1.2516e-2 1.0027e-2 4.815e-3 -4.28e-4 -1.196e-3 -7.41e-4"/>
                    <joint name="joint7"/>
                    <geom class="joint_ring" type="cylinder" size="0.045 0.035" pos="0 0 0.045"/>
                    <body name="hand" pos="0 0 0.107" quat="0.9238795 0 0 -0.3826834">
                      <inertial mass="0.73" pos="-0.01 0 0.03" diaginertia="0.001 0.0025 0.0017"/>
                      <!-- Palm: 6.3 x 20.8 cm across, from 12.9 to 3.7 cm behind the TCP. -->
                      <geom type="box" size="0.0316 0.104 0.023" pos="0 0 0.0434"/>
                      <geom class="joint_ring" type="cylinder" size="0.03 0.013" pos="0 0 0.008"/>
                      <site name="tcp" pos="0 0 0.1034" size="0.006" rgba="1 0.6 0 1" group="4"/>
                      <body name="left_finger" pos="0 0 0.0584">
                        <inertial mass="0.015" pos="0 0.01 0.03" diaginertia="2.375e-6 2.375e-6 7.5e-7"/>
                        <joint name="finger_joint1" class="finger"/>
                        <geom class="finger" name="left_pad" size="0.0105 0.01 0.023" pos="0 0.01 0.031"/>
                      </body>
                      <body name="right_finger" pos="0 0 0.0584" quat="0 0 0 1">
                        <inertial mass="0.015" pos="0 0.01 0.03" diaginertia="2.375e-6 2.375e-6 7.5e-7"/>
                        <joint name="finger_joint2" class="finger"/>
                        <geom class="finger" name="right_pad" size="0.0105 0.01 0.023" pos="0 0.01 0.031"/>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <tendon>
    <fixed name="split">
      <joint joint="finger_joint1" coef="0.5"/>
      <joint joint="finger_joint2" coef="0.5"/>
    </fixed>
  </tendon>

  <equality>
    <joint joint1="finger_joint1" joint2="finger_joint2" solimp="0.95 0.99 0.001" solref="0.005 1"/>
  </equality>

  <actuator>
    <motor class="panda" name="actuator1" joint="joint1" ctrlrange="-87 87"/>
    <motor class="panda" name="actuator2" joint="joint2" ctrlrange="-87 87"/>
    <motor class="panda" name="actuator3" joint="joint3" ctrlrange="-87 87"/>
    <motor class="panda" name="actuator4" joint="joint4" ctrlrange="-87 87"/>
    <motor class="panda" name="actuator5" joint="joint5" ctrlrange="-12 12"/>
    <motor class="panda" name="actuator6" joint="joint6" ctrlrange="-12 12"/>
    <motor class="panda" name="actuator7" joint="joint7" ctrlrange="-12 12"/>
    <!-- Finger position (metres per finger, 0 = closed, 0.04 = open), kp 2000. -->
    <general name="gripper" tendon="split" ctrlrange="0 0.04" forcerange="-100 100"
      gainprm="2000" biastype="affine" biasprm="0 -2000 -40"/>
  </actuator>
</mujoco>
