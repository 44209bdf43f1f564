# Physics rate, home, environment and sensors. Sensor figures are those of a Pixhawk-class IMU
# (ICM-42688-class noise densities at 250 Hz) and a u-blox M8/M9 GPS; rates as PX4's Gazebo
# bridge sends them (IMU 250 Hz, mag 100 Hz, baro 50 Hz, GPS 10 Hz). Every sensor carries noise:
# PX4's validator marks a sensor stale when its value repeats.
kind: sim
physics_rate_hz: 250
home:                               # PX4 SITL's default home (Zurich)
  lat_deg: 47.397742
  lon_deg: 8.545594
  alt_msl_m: 488.0
magnetic_field:                     # WMM near Zurich, 2025
  declination_deg: 3.2
  inclination_deg: 63.6
  strength_gauss: 0.479
wind:
  steady_ned_m_s: [0.0, 0.0, 0.0]
  dryden: {enabled: false}
  gust: {enabled: false}
  disturbance_moment: {enabled: false}
  coefficient_uncertainty: {enabled: false}
sensors:
  accelerometer:                    # m/s^2
    rate_hz: 250
    noise_std: 0.035
    bias_random_walk: 0.0004        # (m/s^2)/sqrt(s)
    initial_bias_std: 0.02
    saturation: 156.9               # 16 g
  gyroscope:                        # rad/s
    rate_hz: 250
    noise_std: 0.0025
    bias_random_walk: 0.00003       # (rad/s)/sqrt(s)
    initial_bias_std: 0.001
    saturation: 34.907              # 2000 deg/s
  magnetometer:
    rate_hz: 125                    # divides 250
    noise_std_gauss: 0.002
    bias_random_walk_gauss: 0.00001
    saturation_gauss: 4.0
  barometer:
    rate_hz: 50
    noise_std_hpa: 0.012            # ~0.1 m
    bias_random_walk_hpa: 0.0002
    temperature_noise_std_c: 0.01
  airspeed:
    rate_hz: 50
    noise_std_hpa: 0.003
    bias_random_walk_hpa: 0.00001
  gps:
    rate_hz: 10
    delay_s: 0.1
    horizontal_noise_std_m: 0.3
    vertical_noise_std_m: 0.5
    velocity_noise_std_m_s: 0.05
    eph_m: 0.9
    epv_m: 1.5
    satellites_visible: 12
    fix_type: 3
