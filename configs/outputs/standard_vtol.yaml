# PX4 output channels -> plant inputs of the dual-system hybrid (quadplane with an A-tail).
# Order of PX4's standard VTOL (airframe 1040, Gazebo): ch1-4 lift motors, ch5 pusher, ch6-8
# servos. 1040's servos are left aileron, right aileron, elevator; this vehicle has one aileron
# channel and an A-tail, described to PX4 with CA_SV_CS0_TYPE = 15 (single-channel aileron),
# CA_SV_CS1_TYPE = 14 (right A-tail), CA_SV_CS2_TYPE = 13 (left A-tail) (control_allocator
# module.yaml), so: ch6 aileron, ch7 right ruddervator, ch8 left ruddervator.
# controls[i] is PX4 output i+1. Motors take 0..1, servos -1..1; a servo's full scale is the
# vehicle's surfaces.<name>.max_deflection_deg unless max_deflection_deg is given here.
# Signs: the plant's positive deflection is trailing edge down (Beard & McLain). PX4 counts a
# surface's deflection positive when it moves up (ActuatorEffectivenessControlSurfaces), so
# the ruddervators are reversed: +1 from PX4 = trailing edge up = nose up. The single aileron
# channel (type 15) is +1 = roll right in both conventions.
kind: outputs
name: standard_vtol_a_tail
channels:
  - {control: 0, actuator: lift_1, input: motor}              # motor 1 front-right CCW
  - {control: 1, actuator: lift_2, input: motor}              # motor 2 rear-left CCW
  - {control: 2, actuator: lift_3, input: motor}              # motor 3 front-left CW
  - {control: 3, actuator: lift_4, input: motor}              # motor 4 rear-right CW
  - {control: 4, actuator: pusher, input: motor}              # motor 5 pusher
  - {control: 5, actuator: aileron, input: servo}             # servo 1, CA_SV_CS0_TYPE 15
  - {control: 6, actuator: ruddervator_right, input: servo, reversed: true}  # servo 2, type 14
  - {control: 7, actuator: ruddervator_left, input: servo, reversed: true}   # servo 3, type 13
