"""The Shake Table II + AMD-2 rig's nominal facts and the rig layer's parameters, SI units.

The facts (channel map, masses, strokes, motors, sensors, rates) come from
Quanser's public setup files and the paper; see docs/twin.md for sources.  The
twin models the same hardware and takes its nominal values from here;
unit-to-unit variation in the twin perturbs *its* copy, never these.  The
rig-layer parameters below them (set-point limits, servo specifications,
timings) are assumptions, each stated with its reason.
"""

import math

__all__ = [
    "G", "CONFIGURATIONS", "DEFAULT_RATE", "WATCHDOG_TIMEOUT",
    "ENC_TABLE", "ENC_CART1", "ENC_CART2", "AI_TABLE_ACC", "AI_FLOOR1_ACC", "AI_FLOOR2_ACC",
    "AI_CART1_ACC", "AI_CART2_ACC", "CART_ACCEL_SENS", "CART_ACCEL_RANGE",
    "AO_TABLE", "AO_CART1", "AO_CART2", "DO_AMP_ENABLE",
    "DI_HOME", "DI_LIMIT_LEFT", "DI_LIMIT_RIGHT", "DI_AMP_FAULT", "AO_RANGE_V", "AI_RANGE_V",
    "ADC_BITS", "DAC_BITS",
    "TABLE_STAGE_MASS", "TABLE_STROKE", "TABLE_SCREW_LEAD", "TABLE_ENCODER_CPR", "TABLE_M_PER_COUNT",
    "TABLE_MOTOR_KT", "TABLE_FORCE_PER_AMP", "TABLE_AMP_GAIN",
    "TABLE_AMP_PEAK_CURRENT", "TABLE_ACC_LIMIT", "TABLE_ACCEL_SENS",
    "CART_MASS", "CART_WEIGHT_MASS", "CART_MOTOR_RM", "CART_MOTOR_KT", "CART_GEARBOX", "CART_PINION_RADIUS",
    "CART_VISCOUS", "CART_M_PER_COUNT", "CART_STROKE", "CART_TRAVEL",
    "CART_AMP_GAIN", "CART_AMP_LIMIT_V", "FLOOR_ACCEL_SENS", "FLOOR_ACCEL_RANGE",
    # rig-layer parameters
    "TABLE_VEL_LIMIT", "TABLE_SOFT_STROKE", "PAYLOAD_MASS", "CART_FORCE_PER_VOLT", "CART_DAMPING",
    "CART_DESIGN_MASS", "CART_LOOP_HZ", "CART_LOOP_ZETA", "TABLE_OVERSHOOT", "TABLE_PEAK_TIME",
    "VELOCITY_FILTER_HZ", "TRIP_RAMP_TIME", "SETTLE_TIME",
]

G = 9.80665  # standard gravity, m/s^2

# --- channel map (Quanser's model for the Q8-USB) ---------------------------
ENC_TABLE, ENC_CART1, ENC_CART2 = 0, 1, 2
AI_TABLE_ACC, AI_FLOOR1_ACC, AI_FLOOR2_ACC = 0, 1, 2
#: The accelerometers on the carts (the inertial shaker's sensor of the paper's Realization 2) on the
#: Q8-USB's first free analog inputs: each reads its cart's absolute acceleration.
AI_CART1_ACC, AI_CART2_ACC = 3, 4
AO_TABLE, AO_CART1, AO_CART2 = 0, 1, 2
DO_AMP_ENABLE = 1
DI_HOME, DI_LIMIT_LEFT, DI_LIMIT_RIGHT, DI_AMP_FAULT = 0, 1, 2, 3
AO_RANGE_V = 10.0  # Q8-USB analog outputs, +/- V
AI_RANGE_V = 10.0  # Q8-USB analog inputs, +/- V
ADC_BITS = 16
DAC_BITS = 16

# --- Shake Table II ----------------------------------------------------------
TABLE_STAGE_MASS = 7.74  # kg
TABLE_STROKE = 0.0762  # m, +/- from centre (mechanical travel)
TABLE_SCREW_LEAD = 0.0127  # m/rev
TABLE_ENCODER_CPR = 8192  # counts/rev (quadrature)
TABLE_M_PER_COUNT = TABLE_SCREW_LEAD / TABLE_ENCODER_CPR  # 1.5503e-6 m/count
TABLE_MOTOR_KT = 0.36  # N m/A
TABLE_FORCE_PER_AMP = TABLE_MOTOR_KT * 2.0 * math.pi / TABLE_SCREW_LEAD  # N/A, ideal screw
TABLE_AMP_GAIN = 1.5  # A/V: current command per AO volt (assumed: +/-10 V spans the 15 A peak)
TABLE_AMP_PEAK_CURRENT = 15.0  # A
TABLE_ACC_LIMIT = 2.5 * G  # m/s^2, Quanser's cap on the set-point
TABLE_ACCEL_SENS = -1.0 / G  # V per m/s^2 (table accelerometer reads -1 g/V)

# --- AMD-2 cart (inertial shaker) --------------------------------------------
CART_MASS = 0.39  # kg, bare cart
CART_WEIGHT_MASS = 0.13  # kg per added weight
CART_MOTOR_RM = 2.6  # ohm
CART_MOTOR_KT = 0.00768  # N m/A (= Km in V s/rad)
CART_GEARBOX = 3.71
CART_PINION_RADIUS = 6.35e-3  # m
CART_VISCOUS = 3.0  # N s/m
CART_M_PER_COUNT = 2.2749e-5  # m/count
CART_STROKE = 0.08  # m, software limit (+/-)
CART_TRAVEL = 0.19  # m, mechanical travel between end stops
CART_AMP_GAIN = 1.0  # V/V (VoltPAQ)
CART_AMP_LIMIT_V = 10.0  # V
FLOOR_ACCEL_SENS = 1.0 / G  # V per m/s^2 (floor accelerometers read 1 g/V)
FLOOR_ACCEL_RANGE = 5.0 * G  # m/s^2
CART_ACCEL_SENS = 1.0 / G  # V per m/s^2: the carts carry the floors' sensor type (1 g/V, +/-5 g)
CART_ACCEL_RANGE = 5.0 * G  # m/s^2

# --- timing ------------------------------------------------------------------
DEFAULT_RATE = 1000.0  # Hz
WATCHDOG_TIMEOUT = 0.005  # s; outputs go to 0 V when it expires

CONFIGURATIONS = ("table", "full", "top", "bottom")

# --- rig-layer parameters (assumptions stated with their reason) -------------
#: m/s; Quanser's Shake Table II product sheet: 66.5 cm/s peak velocity
#: (same figure as rths_design.limits).  Set-point velocity limit.
TABLE_VEL_LIMIT = 0.665
#: m; soft stroke limit on the measured table position and on its reference,
#: 4 mm inside the mechanical end of travel, so that it trips before the limit
#: switches (2 mm inside) rather than on the same sample; commands designed by
#: rths_design.limits keep 5 mm clear.
TABLE_SOFT_STROKE = TABLE_STROKE - 0.004
#: kg carried by the stage in each configuration, for the servo design only:
#: one story unit is its base (0.68 kg), floor plate (1.85 kg, derived from
#: the paper's frequencies in rths_runtime/twin/params.py) and a cart with two
#: weights (0.65 kg), about 3.2 kg.  The loop tolerates a wrong guess: the
#: peak time scales with sqrt(mass), stability is kept.
PAYLOAD_MASS = {"table": 0.0, "full": 6.4, "top": 3.2, "bottom": 3.2}
#: N/V: stall force of the AMD-2 cart per amplifier volt, Kt Kg / (Rm r).
CART_FORCE_PER_VOLT = CART_AMP_GAIN * CART_MOTOR_KT * CART_GEARBOX / (CART_MOTOR_RM * CART_PINION_RADIUS)
#: N s/m: viscous damping plus back-EMF damping of the cart, c + Kt Km Kg^2 / (Rm r^2).
CART_DAMPING = CART_VISCOUS + CART_MOTOR_KT**2 * CART_GEARBOX**2 / (CART_MOTOR_RM * CART_PINION_RADIUS**2)
#: kg; cart mass assumed for the cart servo design (two added weights, as
#: in the twin's story units).
CART_DESIGN_MASS = CART_MASS + 2 * CART_WEIGHT_MASS
#: Hz and damping ratio of the cart position loop: fast enough to follow the
#: 0-10 Hz band with compensation, slow enough that a 1 cm error asks ~4 V.
CART_LOOP_HZ = 6.0
CART_LOOP_ZETA = 0.7
#: Quanser's table position-loop specification: 2 % overshoot, 0.025 s peak time.
TABLE_OVERSHOOT = 0.02
TABLE_PEAK_TIME = 0.025
#: Hz; corner of the first-order low-pass on the encoder-difference velocity:
#: well above the table loop's ~32 Hz crossover (about 9 deg of lag there).
VELOCITY_FILTER_HZ = 200.0
#: s; after a trip, commands are ramped linearly to zero over this time while
#: the table holds the position where it tripped (50 samples at 1 kHz).
TRIP_RAMP_TIME = 0.05
#: s; accelerometer bias averaging time at start, outputs at 0 V.
SETTLE_TIME = 0.5
