<!--
  humanoid30: the embedded default robot of wbqp_jax, written for this project.

  Structure: a floating pelvis (free joint) and exactly 30 actuated hinge joints
    legs   6 + 6  hip yaw (z), hip roll (x), hip pitch (y), knee (y), ankle pitch (y), ankle roll (x)
    waist  3      yaw (z), roll (x), pitch (y)
    arms   7 + 7  shoulder pitch (y), shoulder roll (x), shoulder yaw (z), elbow (y),
                  wrist roll (z), wrist pitch (y), wrist yaw (x)
    neck   1      yaw (z)
  so nq = 37, nv = 36, nu = 30.  Axes: x forward, y left, z up.  Positive hip pitch swings the leg
  backwards, positive knee flexes it.  Total mass is 54.6 kg, height about 1.55 m.

  Masses are set per geom (`mass=`); MuJoCo derives each body's COM and inertia from its geoms'
  shapes (inertiafromgeom="auto"), so the inertias are those of solid boxes/capsules of those masses.

  Actuators: one motor per joint, gear 1, ctrlrange = forcerange = [-tau_max, tau_max], so ctrl = tau
  (N m) and MuJoCo clips exactly at the torque limits the QP uses.

  Contact: only the two feet touch the floor (explicit <pair>s; every geom has contype = conaffinity = 0,
  so there is no self-collision).  Each foot is a flat box whose four sole corners are the QP's contact
  lattice; MuJoCo's box-plane collision produces contacts at exactly those corners.

  Contact settings, chosen to approximate the QP's rigid, non-slipping contact (ENVIRONMENT.md,
  "Soft contact vs the rigid-contact model"):
    timestep 0.002, Euler, Newton solver, 4 iterations (8 line-search iterations);
    elliptic friction cone, impratio 1;
    solref = (0.004, 1): time constant 2 * timestep, the stiffest MuJoCo accepts, critically damped;
    solimp = (0.95, 0.99, 0.001, 0.5, 2): high impedance for near-rigid normal contact, but below the
      0.9999 that gives NaN in float32 MJX;
    friction 1.0 (sliding), the QP's pyramid uses a smaller mu (0.7) for margin.
  Measured rigidity (C MuJoCo, standing, small random torques, forces inside the cone): qacc is
  within 1.6 % of the rigid-contact solution, contact points accelerate ~0.3 m/s^2.  solimp
  (0.99, 0.999) halves that to 0.3 % / 0.07 m/s^2 but gave a 8 rad/s velocity spike at the
  first touch-down in float32 MJX, so the float32-safe (0.95, 0.99) is kept.
  Why impratio 1 and not the 10 of ENVIRONMENT.md: measured on this model (C MuJoCo, PD standing),
  impratio >= 2 makes a foot touching down with a little tangential velocity (or the first step
  from the keyframe, soles 3e-5 m above the floor) produce friction-driven impulses of several kN
  on the 1 kg feet and the simulation diverges (impratio 5-10: diverges in 7-400 steps; 2-3:
  diverges after a 1 cm drop at 0.3 m/s), while impratio 1 survives all of these.  The price is
  creep: a 27 kg box with these settings under a tangential force of 0.5 mu m g slides
  0.13 mm/s (impratio 10: 0.013 mm/s), small against a control tick.
  Joint damping 0.1 N m s/rad and armature 0.01 kg m^2 everywhere: small, for numerical sanity.
-->
<mujoco model="humanoid30">
  <compiler angle="radian" autolimits="true" inertiafromgeom="auto"/>

  <option timestep="0.002" integrator="Euler" solver="Newton" iterations="4" ls_iterations="8"
          cone="elliptic" impratio="1" gravity="0 0 -9.81"/>

  <size memory="1M"/>

  <default>
    <joint type="hinge" damping="0.1" armature="0.01" limited="true"/>
    <geom contype="0" conaffinity="0" rgba="0.7 0.7 0.75 1"/>
    <motor gear="1" ctrllimited="true" forcelimited="true"/>
    <default class="link">
      <geom type="capsule" size="0.04"/>
    </default>
    <default class="foot">
      <geom type="box" size="0.11 0.045 0.02" pos="0.035 0 -0.05" rgba="0.3 0.3 0.35 1"/>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.25 0.3 0.35" rgb2="0.35 0.4 0.45"
             width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="8 8" reflectance="0.1"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 4" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid"/>

    <body name="pelvis" pos="0 0 0.9">
      <freejoint name="root"/>
      <geom name="pelvis" type="box" size="0.09 0.13 0.07" mass="8"/>
      <camera name="track" mode="trackcom" pos="0 -3 0.3" xyaxes="1 0 0 0 0.1 1"/>

      <!-- ===================== left leg ===================== -->
      <body name="left_hip_yaw_link" pos="0 0.1 -0.08">
        <joint name="left_hip_yaw" axis="0 0 1" range="-0.7 0.7"/>
        <geom type="cylinder" size="0.045 0.02" mass="1"/>
        <body name="left_hip_roll_link" pos="0 0 -0.05">
          <joint name="left_hip_roll" axis="1 0 0" range="-0.5 0.7"/>
          <geom type="sphere" size="0.05" mass="1"/>
          <body name="left_thigh" pos="0 0 0">
            <joint name="left_hip_pitch" axis="0 1 0" range="-2.2 0.8"/>
            <geom class="link" fromto="0 0 -0.02 0 0 -0.38" size="0.06" mass="4"/>
            <body name="left_shin" pos="0 0 -0.4">
              <joint name="left_knee" axis="0 1 0" range="-0.05 2.4"/>
              <geom class="link" fromto="0 0 -0.02 0 0 -0.38" size="0.045" mass="2.5"/>
              <body name="left_ankle_link" pos="0 0 -0.4">
                <joint name="left_ankle_pitch" axis="0 1 0" range="-0.9 0.6"/>
                <geom type="sphere" size="0.03" mass="0.3"/>
                <body name="left_foot" pos="0 0 0">
                  <joint name="left_ankle_roll" axis="1 0 0" range="-0.4 0.4"/>
                  <geom name="left_foot" class="foot" mass="1"/>
                  <site name="left_sole" pos="0.035 0 -0.07" size="0.01"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>

      <!-- ===================== right leg ===================== -->
      <body name="right_hip_yaw_link" pos="0 -0.1 -0.08">
        <joint name="right_hip_yaw" axis="0 0 1" range="-0.7 0.7"/>
        <geom type="cylinder" size="0.045 0.02" mass="1"/>
        <body name="right_hip_roll_link" pos="0 0 -0.05">
          <joint name="right_hip_roll" axis="1 0 0" range="-0.7 0.5"/>
          <geom type="sphere" size="0.05" mass="1"/>
          <body name="right_thigh" pos="0 0 0">
            <joint name="right_hip_pitch" axis="0 1 0" range="-2.2 0.8"/>
            <geom class="link" fromto="0 0 -0.02 0 0 -0.38" size="0.06" mass="4"/>
            <body name="right_shin" pos="0 0 -0.4">
              <joint name="right_knee" axis="0 1 0" range="-0.05 2.4"/>
              <geom class="link" fromto="0 0 -0.02 0 0 -0.38" size="0.045" mass="2.5"/>
              <body name="right_ankle_link" pos="0 0 -0.4">
                <joint name="right_ankle_pitch" axis="0 1 0" range="-0.9 0.6"/>
                <geom type="sphere" size="0.03" mass="0.3"/>
                <body name="right_foot" pos="0 0 0">
                  <joint name="right_ankle_roll" axis="1 0 0" range="-0.4 0.4"/>
                  <geom name="right_foot" class="foot" mass="1"/>
                  <site name="right_sole" pos="0.035 0 -0.07" size="0.01"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>

      <!-- ===================== waist, torso, head ===================== -->
      <body name="waist_yaw_link" pos="0 0 0.08">
        <joint name="waist_yaw" axis="0 0 1" range="-1.0 1.0"/>
        <geom type="cylinder" size="0.06 0.02" mass="0.5"/>
        <body name="waist_roll_link" pos="0 0 0.04">
          <joint name="waist_roll" axis="1 0 0" range="-0.5 0.5"/>
          <geom type="sphere" size="0.05" mass="0.5"/>
          <body name="torso" pos="0 0 0">
            <joint name="waist_pitch" axis="0 1 0" range="-0.5 1.0"/>
            <geom name="torso" type="box" pos="0 0 0.22" size="0.1 0.15 0.2" mass="14"/>
            <site name="torso_center" pos="0 0 0.22" size="0.01"/>

            <body name="head" pos="0 0 0.45">
              <joint name="neck_yaw" axis="0 0 1" range="-1.2 1.2"/>
              <geom type="sphere" pos="0 0 0.1" size="0.09" mass="3"/>
            </body>

            <!-- left arm -->
            <body name="left_shoulder_pitch_link" pos="0 0.19 0.38">
              <joint name="left_shoulder_pitch" axis="0 1 0" range="-2.8 2.0"/>
              <geom type="sphere" size="0.04" mass="0.5"/>
              <body name="left_shoulder_roll_link" pos="0 0.03 0">
                <joint name="left_shoulder_roll" axis="1 0 0" range="-0.3 2.2"/>
                <geom type="sphere" size="0.04" mass="0.5"/>
                <body name="left_upper_arm" pos="0 0 0">
                  <joint name="left_shoulder_yaw" axis="0 0 1" range="-1.5 1.5"/>
                  <geom class="link" fromto="0 0 -0.02 0 0 -0.26" size="0.035" mass="1.5"/>
                  <body name="left_forearm" pos="0 0 -0.28">
                    <joint name="left_elbow" axis="0 1 0" range="-2.3 0.1"/>
                    <geom class="link" fromto="0 0 -0.02 0 0 -0.23" size="0.03" mass="1"/>
                    <body name="left_wrist_roll_link" pos="0 0 -0.25">
                      <joint name="left_wrist_roll" axis="0 0 1" range="-1.8 1.8"/>
                      <geom type="sphere" size="0.025" mass="0.3"/>
                      <body name="left_wrist_pitch_link" pos="0 0 0">
                        <joint name="left_wrist_pitch" axis="0 1 0" range="-1.2 1.2"/>
                        <geom type="sphere" size="0.025" mass="0.3"/>
                        <body name="left_hand" pos="0 0 0">
                          <joint name="left_wrist_yaw" axis="1 0 0" range="-1.2 1.2"/>
                          <geom type="box" pos="0 0 -0.06" size="0.015 0.04 0.05" mass="0.4"/>
                          <site name="left_palm" pos="0 0 -0.06" size="0.01"/>
                        </body>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>

            <!-- right arm -->
            <body name="right_shoulder_pitch_link" pos="0 -0.19 0.38">
              <joint name="right_shoulder_pitch" axis="0 1 0" range="-2.8 2.0"/>
              <geom type="sphere" size="0.04" mass="0.5"/>
              <body name="right_shoulder_roll_link" pos="0 -0.03 0">
                <joint name="right_shoulder_roll" axis="1 0 0" range="-2.2 0.3"/>
                <geom type="sphere" size="0.04" mass="0.5"/>
                <body name="right_upper_arm" pos="0 0 0">
                  <joint name="right_shoulder_yaw" axis="0 0 1" range="-1.5 1.5"/>
                  <geom class="link" fromto="0 0 -0.02 0 0 -0.26" size="0.035" mass="1.5"/>
                  <body name="right_forearm" pos="0 0 -0.28">
                    <joint name="right_elbow" axis="0 1 0" range="-2.3 0.1"/>
                    <geom class="link" fromto="0 0 -0.02 0 0 -0.23" size="0.03" mass="1"/>
                    <body name="right_wrist_roll_link" pos="0 0 -0.25">
                      <joint name="right_wrist_roll" axis="0 0 1" range="-1.8 1.8"/>
                      <geom type="sphere" size="0.025" mass="0.3"/>
                      <body name="right_wrist_pitch_link" pos="0 0 0">
                        <joint name="right_wrist_pitch" axis="0 1 0" range="-1.2 1.2"/>
                        <geom type="sphere" size="0.025" mass="0.3"/>
                        <body name="right_hand" pos="0 0 0">
                          <joint name="right_wrist_yaw" axis="1 0 0" range="-1.2 1.2"/>
                          <geom type="box" pos="0 0 -0.06" size="0.015 0.04 0.05" mass="0.4"/>
                          <site name="right_palm" pos="0 0 -0.06" size="0.01"/>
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
    </body>
  </worldbody>

  <contact>
    <!-- The only collision pairs: feet vs floor.  Settings as documented at the top of this file. -->
    <pair name="left_foot_floor" geom1="left_foot" geom2="floor" condim="3" friction="1 1 0.005 0.0001 0.0001"
          solref="0.004 1" solimp="0.95 0.99 0.001 0.5 2"/>
    <pair name="right_foot_floor" geom1="right_foot" geom2="floor" condim="3" friction="1 1 0.005 0.0001 0.0001"
          solref="0.004 1" solimp="0.95 0.99 0.001 0.5 2"/>
  </contact>

  <actuator>
    <motor name="left_hip_yaw" joint="left_hip_yaw" ctrlrange="-100 100" forcerange="-100 100"/>
    <motor name="left_hip_roll" joint="left_hip_roll" ctrlrange="-150 150" forcerange="-150 150"/>
    <motor name="left_hip_pitch" joint="left_hip_pitch" ctrlrange="-200 200" forcerange="-200 200"/>
    <motor name="left_knee" joint="left_knee" ctrlrange="-250 250" forcerange="-250 250"/>
    <motor name="left_ankle_pitch" joint="left_ankle_pitch" ctrlrange="-80 80" forcerange="-80 80"/>
    <motor name="left_ankle_roll" joint="left_ankle_roll" ctrlrange="-40 40" forcerange="-40 40"/>
    <motor name="right_hip_yaw" joint="right_hip_yaw" ctrlrange="-100 100" forcerange="-100 100"/>
    <motor name="right_hip_roll" joint="right_hip_roll" ctrlrange="-150 150" forcerange="-150 150"/>
    <motor name="right_hip_pitch" joint="right_hip_pitch" ctrlrange="-200 200" forcerange="-200 200"/>
    <motor name="right_knee" joint="right_knee" ctrlrange="-250 250" forcerange="-250 250"/>
    <motor name="right_ankle_pitch" joint="right_ankle_pitch" ctrlrange="-80 80" forcerange="-80 80"/>
    <motor name="right_ankle_roll" joint="right_ankle_roll" ctrlrange="-40 40" forcerange="-40 40"/>
    <motor name="waist_yaw" joint="waist_yaw" ctrlrange="-100 100" forcerange="-100 100"/>
    <motor name="waist_roll" joint="waist_roll" ctrlrange="-100 100" forcerange="-100 100"/>
    <motor name="waist_pitch" joint="waist_pitch" ctrlrange="-100 100" forcerange="-100 100"/>
    <motor name="neck_yaw" joint="neck_yaw" ctrlrange="-10 10" forcerange="-10 10"/>
    <motor name="left_shoulder_pitch" joint="left_shoulder_pitch" ctrlrange="-40 40" forcerange="-40 40"/>
    <motor name="left_shoulder_roll" joint="left_shoulder_roll" ctrlrange="-40 40" forcerange="-40 40"/>
    <motor name="left_shoulder_yaw" joint="left_shoulder_yaw" ctrlrange="-30 30" forcerange="-30 30"/>
    <motor name="left_elbow" joint="left_elbow" ctrlrange="-40 40" forcerange="-40 40"/>
    <motor name="left_wrist_roll" joint="left_wrist_roll" ctrlrange="-15 15" forcerange="-15 15"/>
    <motor name="left_wrist_pitch" joint="left_wrist_pitch" ctrlrange="-15 15" forcerange="-15 15"/>
    <motor name="left_wrist_yaw" joint="left_wrist_yaw" ctrlrange="-15 15" forcerange="-15 15"/>
    <motor name="right_shoulder_pitch" joint="right_shoulder_pitch" ctrlrange="-40 40" forcerange="-40 40"/>
    <motor name="right_shoulder_roll" joint="right_shoulder_roll" ctrlrange="-40 40" forcerange="-40 40"/>
    <motor name="right_shoulder_yaw" joint="right_shoulder_yaw" ctrlrange="-30 30" forcerange="-30 30"/>
    <motor name="right_elbow" joint="right_elbow" ctrlrange="-40 40" forcerange="-40 40"/>
    <motor name="right_wrist_roll" joint="right_wrist_roll" ctrlrange="-15 15" forcerange="-15 15"/>
    <motor name="right_wrist_pitch" joint="right_wrist_pitch" ctrlrange="-15 15" forcerange="-15 15"/>
    <motor name="right_wrist_yaw" joint="right_wrist_yaw" ctrlrange="-15 15" forcerange="-15 15"/>
  </actuator>

  <keyframe>
    <!-- Knees bent 0.6 rad, feet flat, soles at z = 0; arms slightly abducted, elbows bent. -->
    <key name="stand" qpos="0 0 0.9643 1 0 0 0
      0 0 -0.3 0.6 -0.3 0
      0 0 -0.3 0.6 -0.3 0
      0 0 0
      0
      0 0.15 0 -0.3 0 0 0
      0 -0.15 0 -0.3 0 0 0"/>
  </keyframe>
</mujoco>
