# Signal map: DBC signals -> canonical channels of the data contract (shared/design/data-contract.md).
# A different car needs a new DBC and a new map like this one; nothing downstream knows DBC names
# (another car's: tests/fixtures/dbc/toyota_signals.yaml). Syntax: pipeline/canbus/signalmap.py.
# Per channel: message, signal (or signals: [coarse, fine], summed), the signal's unit (converted to the
# channel's unit), optional factor/offset applied after the unit conversion, invert: true for a sensor axis
# pointing the other way, and optional sign taken from another signal of the same message.
# Axes: x forward, y left, z up; az is gravity-compensated (about 0 at rest): a raw IMU needs offset: -9.80665.
# dbc: is resolved relative to THIS FILE's folder (data/dbc/), not the working directory; --dbc replaces it.
dbc: reinvbc_testcar.dbc
vehicle: wey_vv5
channels:
  v:          {message: GROUND_SPEED,      signal: GndSpd,        unit: km/h}
  w_fl:       {message: WHEEL_SPEED_FRONT, signal: WhlSpd_FL,     unit: km/h}
  w_fr:       {message: WHEEL_SPEED_FRONT, signal: WhlSpd_FR,     unit: km/h}
  w_rl:       {message: WHEEL_SPEED_REAR,  signal: WhlSpd_RL,     unit: km/h}
  w_rr:       {message: WHEEL_SPEED_REAR,  signal: WhlSpd_RR,     unit: km/h}
  ax:         {message: IMU_ACCEL,         signal: AccelX,        unit: m/s^2}
  ay:         {message: IMU_ACCEL,         signal: AccelY,        unit: m/s^2}
  az:         {message: IMU_ACCEL,         signal: AccelZ,        unit: m/s^2}
  pitch_rate: {message: IMU_RATES,         signal: PitchRate,     unit: rad/s}
  roll_rate:  {message: IMU_RATES,         signal: RollRate,      unit: rad/s}
  yaw_rate:   {message: IMU_RATES,         signal: YawRate,       unit: rad/s}
  p_fl:       {message: BRAKE_PRESSURE,    signal: WhlPress_FL,   unit: MPa}
  p_fr:       {message: BRAKE_PRESSURE,    signal: WhlPress_FR,   unit: MPa}
  p_rl:       {message: BRAKE_PRESSURE,    signal: WhlPress_RL,   unit: MPa}
  p_rr:       {message: BRAKE_PRESSURE,    signal: WhlPress_RR,   unit: MPa}
  f_brake:    {message: DRIVER_PEDALS,     signal: BrkPedalForce, unit: N}
  f_acc:      {message: DRIVER_PEDALS,     signal: AccPedalForce, unit: N}
  steer:      {message: STEERING,          signal: SteerWhlAngle, unit: rad}
  u_fl:       {message: HCU_VALVE_CMD,     signal: ValveCmd_FL,   unit: code}
  u_fr:       {message: HCU_VALVE_CMD,     signal: ValveCmd_FR,   unit: code}
  u_rl:       {message: HCU_VALVE_CMD,     signal: ValveCmd_RL,   unit: code}
  u_rr:       {message: HCU_VALVE_CMD,     signal: ValveCmd_RR,   unit: code}
# Safety messages: rolling counter and checksum signals, checked by the decoder's quality gate.
# Algorithms: crc8_j1850 (data ID = the ID's low byte), crc8_autosar (+ data_id), sum8, toyota_sum8,
# honda_nibble, xor8 (pipeline/canbus/e2e.py).
integrity:
  WHEEL_SPEED_FRONT: {counter: WhlSpdF_Counter,  checksum: WhlSpdF_Checksum,  algorithm: crc8_j1850}
  WHEEL_SPEED_REAR:  {counter: WhlSpdR_Counter,  checksum: WhlSpdR_Checksum,  algorithm: crc8_j1850}
  GROUND_SPEED:      {counter: GndSpd_Counter,   checksum: GndSpd_Checksum,   algorithm: crc8_j1850}
  STEERING:          {counter: Steer_Counter,    checksum: Steer_Checksum,    algorithm: crc8_j1850}
  HCU_VALVE_CMD:     {counter: ValveCmd_Counter, checksum: ValveCmd_Checksum, algorithm: crc8_j1850}
  IMU_ACCEL:         {counter: Accel_Counter,    checksum: Accel_Checksum,    algorithm: crc8_j1850}
  IMU_RATES:         {counter: Rates_Counter,    checksum: Rates_Checksum,    algorithm: crc8_j1850}
  BRAKE_PRESSURE:    {counter: WhlPress_Counter, checksum: WhlPress_Checksum, algorithm: crc8_j1850}
  DRIVER_PEDALS:     {counter: Pedals_Counter,   checksum: Pedals_Checksum,   algorithm: crc8_j1850}
