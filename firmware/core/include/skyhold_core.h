/* skyhold portable control core (protocol v2, issue #11).
 *
 * C11, no heap, no libm, no board code: the board shell (STM32F051 or the host twin)
 * reads the sensors, calls sh_core_step() once per control tick, moves bytes between
 * the UART and sh_core_rx()/sh_core_tx(), and writes the parameter page when
 * sh_core_save_pending() says so.
 *
 * Context: every function here must be called from one context (the main loop or the
 * control tick), never concurrently from an ISR: sh_core_rx() handles complete frames at
 * once and puts its replies (ACK, PARAM_VALUE, TIMESYNC) into the TX ring before it
 * returns. TELEMETRY (every telemetry_divider ticks) and STATUS (every loop_rate_hz/10
 * ticks) are queued from inside sh_core_step(), after the control law. When the TX ring
 * has no room for a whole frame, the frame is dropped (counted in tx_dropped).
 *
 * Wire bytes: /work/plan/v2.md, docs/serial-protocol.md (v2).
 */
#ifndef SKYHOLD_CORE_H
#define SKYHOLD_CORE_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* ---------------------------------------------------------------- sizes and enums */
#define SH_PROTOCOL_VERSION 2u
#define SH_MAX_RAW_FRAME 64u     /* longest accepted raw frame (header+payload+crc) */
#define SH_MAX_ENCODED_FRAME 65u /* COBS-encoded, without the 0x00 delimiter */
#define SH_TX_RING 256u          /* bytes, a power of two: 5 telemetry frames (43 bytes each) */
#define SH_PARAM_MAX 48u         /* capacity of the parameter value array */
#define SH_PAGE_SIZE 1024u       /* STM32F051 flash page (RM0091 3.2.1) */
#define SH_PAGE_MAGIC 0x50594B53u /* bytes 'S','K','Y','P' as u32 little-endian */
#define SH_PAGE_LAYOUT 1u
#define SH_AID_SLOTS 128u        /* gyro-aid ring: slots of 2^aid_shift ticks (a power of two) */

enum sh_mode { SH_IDLE = 0, SH_MANUAL = 1, SH_STABILISE = 2, SH_TRACK = 3, SH_SAFE = 4 };

enum sh_fault {
    SH_F_WATCHDOG = 1u << 0,
    SH_F_GYRO_CALIBRATING = 1u << 1,
    SH_F_GYRO_SATURATED = 1u << 2,
    SH_F_MOTOR_SATURATED = 1u << 3,
    SH_F_TARGET_LOST = 1u << 4,
    SH_F_ANGLE_LIMIT = 1u << 5,
    SH_F_LOOP_OVERRUN = 1u << 6,
    SH_F_SENSOR_ERROR = 1u << 7,
    SH_F_TARGET_REJECTED = 1u << 8,
    SH_F_RATE_LIMIT = 1u << 9
};

enum sh_ack {
    SH_OK = 0, SH_UNKNOWN_COMMAND = 1, SH_OUT_OF_RANGE = 2, SH_NOT_FINITE = 3,
    SH_BAD_STATE = 4, SH_UNKNOWN_PARAM = 5, SH_READ_ONLY = 6, SH_BUSY = 7,
    SH_STORAGE_ERROR = 8
};

enum sh_cmd {
    SH_CMD_SET_MODE = 1, SH_CMD_SET_POSITION = 2, SH_CMD_SET_RATE = 3,
    SH_CMD_CALIBRATE_GYRO = 4, SH_CMD_SAVE_PARAMS = 5
};

enum sh_msg_id {
    SH_MSG_TELEMETRY = 0x01, SH_MSG_STATUS = 0x02, SH_MSG_ACK = 0x03, SH_MSG_PARAM_VALUE = 0x04,
    SH_MSG_TARGET = 0x10, SH_MSG_COMMAND = 0x11, SH_MSG_PARAM_GET = 0x12, SH_MSG_PARAM_SET = 0x13,
    SH_MSG_HEARTBEAT = 0x20, SH_MSG_TIMESYNC = 0x21
};

/* receive error causes, in check order (index into sh_core.rx_err) */
enum sh_rx_err {
    SH_RX_OVERRUN = 0, SH_RX_COBS = 1, SH_RX_SHORT = 2, SH_RX_CRC = 3, SH_RX_VERSION = 4,
    SH_RX_UNKNOWN_ID = 5, SH_RX_LENGTH = 6, SH_RX_FIELD = 7, SH_RX_NCAUSES = 8
};

/* params_source (STATUS) */
enum sh_params_source { SH_SRC_DEFAULTS = 0, SH_SRC_SAVED = 1, SH_SRC_INVALID = 2 };

/* ---------------------------------------------------------------- I/O types (fixed) */
typedef struct {            /* one tick's raw readings */
    int16_t gyro_p[3];      /* platform MPU-9150 x_p,y_p,z_p, LSB (131 per deg/s) */
    int16_t gyro_b[3];      /* base MPU-9150 x_b,y_b,z_b, LSB */
    uint16_t pot[2];        /* 12-bit ADC counts: [0] psi (yaw), [1] theta (pitch) */
    uint8_t ok;             /* bit0 platform gyro read ok, bit1 base gyro ok, bit2 ADC ok */
} sh_sensors_t;

typedef struct { float duty[2]; } sh_drive_t;   /* [0] yaw, [1] pitch, in [-1, 1] */

#define SH_OK_GYRO_P 0x01u
#define SH_OK_GYRO_B 0x02u
#define SH_OK_ADC 0x04u
#define SH_OK_ALL 0x07u

/* ---------------------------------------------------------------- the core's state */
/* Fixed point of the per-tick path (the Cortex-M0 has no FPU: a soft-float add or multiply
 * is 80-90 instructions, an int32 multiply 1, a 32x32->64 product a ~25-instruction libgcc
 * call). Every state of the tick is an int32 in one of these units; products are formed in
 * int64 and shifted back with rounding (half up) and saturation to +-(2^31-1).
 *
 *   unit  1 count =                          per SI unit          int32 range    used for
 *   W     2^-14 gyro LSB = radians(1/131)/2^14  122 974 160 per rad/s  +-17.5 rad/s  rates, rate refs, rate errors
 *   A     1e-4 rad / 2^12                    40 960 000 per rad     +-52 rad       psi, theta, pos_cmd, limits
 *   E     1e-5 rad / 2^12                    409 600 000 per rad    +-5.2 rad      tracking errors, P+lag states
 *   D     1 / (32767 * 2^8) duty             8 388 352 per 1.0      +-256          duties, PI+lag p and y
 *   XI    D / 2^8 = 1 / (32767 * 2^16) duty  2 147 418 112 per 1.0  +-1.0          PI integrators (|xi| <= integrator_limit <= 1)
 *   Q23   gain x 2^23 (W->D, E->W, A->W)     range +-256                          kp, ki T/2, track k, pos_kp
 *   Q30   x 2^30                             range +-2                            Tustin lag b, a (|b|, |a| < 1)
 *
 * The telemetry units are the W, A, E and D counts shifted right by 14, 12, 12 and 8 bits
 * (round half away from zero, saturated at +-32767), so TELEMETRY/STATUS need no multiply.
 * Gyro rates: (LSB << 14) - bias, the bias = round(2^14 x sum / n) of the calibration;
 * |LSB - bias| <= 65534 LSB < 2^17, so a W never overflows. psi/theta saturate at +-52 rad
 * (far beyond the hard limits: SAFE). Parameters, commands and targets arrive in float32 and
 * are converted once (apply_params, command(), target()). */
typedef struct {            /* PI + lag (Tustin), see controllers.py PiLagController */
    int32_t kp, ki_half;    /* Q23: D per W */
    int32_t lb, la;         /* Q30 lag coefficients */
    int32_t xi;             /* XI */
    int32_t e1;             /* W: last error */
    int32_t p1, y1;         /* D: last PI output, last lag output */
} sh_pilag_t;

typedef struct {            /* P + lag (Tustin), see controllers.py PLagController */
    int32_t k;              /* Q23: W per E */
    int32_t lb, la;         /* Q30 */
    int32_t x1, y1;         /* E */
} sh_plag_t;

typedef struct sh_core {
    /* parameters (index = generated table order, see sh_params_gen.h) */
    float p[SH_PARAM_MAX];
    /* clock */
    uint64_t tick;
    uint32_t rate_hz;           /* loop_rate_hz, fixed at init */
    uint32_t status_div;        /* loop_rate_hz / 10 */
    /* mode and faults */
    uint8_t mode;
    uint8_t params_source;
    uint8_t motors_off;         /* SAFE entered on a sensor/limit fault: motors off */
    uint8_t link_seen;
    uint32_t faults;
    uint32_t latched;           /* SENSOR_ERROR / ANGLE_LIMIT latched until SET_MODE IDLE */
    uint64_t time_us;           /* floor(tick * 1e6 / rate_hz), kept incrementally */
    uint32_t us_step, us_rem_step, us_rem; /* 1e6 / rate: quotient, remainder, accumulator */
    uint32_t tel_count, status_count;
    float period;               /* 1 / rate_hz (s) */
    /* derived from parameters once (apply_params), not per tick */
    uint32_t tel_div;           /* telemetry_divider */
    uint32_t watchdog_us, target_timeout_us;
    int64_t pot_k;              /* A per pot count, x 2^8 */
    int32_t pot_zero[2];        /* pot zero counts x 2^16 */
    int32_t lim[2];             /* A: psi_limit_rad, theta_limit_rad */
    int32_t hard[2];            /* A: limit + limit_zone_rad: beyond -> SAFE, motors off */
    int32_t zone_start[2];      /* A: limit - limit_zone_rad */
    int32_t pos_kp;             /* Q23: W per A */
    int32_t pos_rate_max, rate_cmd_max; /* W */
    int32_t duty_max;           /* D */
    int32_t xi_limit;           /* XI: integrator_limit */
    int32_t slew_step;          /* D: duty_slew_per_s * period */
    uint8_t secant_on;
    uint16_t cam_w;             /* TARGET width the cached rpp is for (0: none) */
    float rpp;                  /* rad per pixel at the centre for cam_w */
    int32_t rpp_q40;            /* rpp x 2^40 (0: too large for the fixed-point path) */
    uint32_t max_age_us;        /* target_max_age_ms * 1000 */
    int32_t jump_e;             /* E: target_max_jump_rad */
    uint64_t last_host_us;
    /* gyro calibration (exact: int32 sums of int16 samples) */
    int32_t cal_sum[6];
    int32_t cal_n;
    int32_t cal_left;
    int32_t bias[6];            /* W: round(2^14 cal_sum / cal_n) of the finished calibration */
    /* measurements of the last tick */
    int32_t rates[6];           /* W: bias-corrected p x,y,z then b x,y,z */
    int32_t psi, theta;         /* A */
    /* setpoints and outputs */
    int32_t pos_cmd[2];         /* A */
    int32_t rate_sp[2];         /* W */
    int32_t rate_cmd[2];        /* W */
    int32_t duty[2];            /* D */
    int32_t track_err[2];       /* E */
    uint8_t target_valid;
    uint8_t save_pending;
    uint16_t save_request_id;
    uint64_t target_us;
    int32_t target_wmax;        /* W: largest |platform rate| (y_p, z_p) since the last target */
    uint32_t targets_rejected;
    /* controllers */
    sh_pilag_t rate_ctl[2];
    sh_plag_t track_ctl[2];
    /* skyhold control elements (#16), derived from parameters by apply_params */
    uint8_t aid_on;             /* gyro_aid */
    uint8_t comp_on;            /* friction, dead-time or base-rate feed-forward on */
    uint8_t aid_shift;          /* ring slot = 2^aid_shift ticks */
    uint8_t ring_head;          /* newest slot */
    uint16_t ring_fill;         /* valid slots (0 after a reset) */
    uint16_t slot_count;        /* ticks since the newest slot */
    int32_t fric_max[2];        /* D: fric_comp_*_duty */
    int32_t fric_gain[2];       /* Q23 D per W: fric_comp_*_duty / fric_comp_band_rad_s */
    int32_t dt_max;             /* D: deadtime_comp_duty */
    int32_t dt_gain;            /* Q23 D per D: deadtime_comp_duty / deadtime_band_duty */
    int32_t ff_gain[2];         /* Q23 D per W: base_ff_gain x ff_duty_per_rad_s_* */
    int32_t ti_k[2];            /* Q23 (W x 16) per E and tick: track_*_ki x period */
    int32_t ti_lim;             /* W x 16: track_i_limit_rad_s */
    int32_t ti[2];              /* W x 16: tracking integrators */
    int32_t ti_e[2];            /* E: track_i_limit_rad_s / track_*_kp: integrate only within it */
    int32_t brake_e[2];         /* E: a / kp^2, where sqrt(2 a (|e| - a / 2 kp^2)) meets kp |e| */
    int32_t brake_g[2];         /* Q16 (W / 2^13)^2 per E: 2 a (0: braking curve off) */
    int32_t brake_emin;         /* E: yaw's a / kp^2 at the cos(theta) of the hard limit (>= 0) */
    int32_t aid_k;              /* Q24: E per phi count */
    uint32_t tpus_q32;          /* control ticks per microsecond x 2^32 */
    uint32_t phi[2];            /* integrated platform rate, yaw about z_p and pitch about
                                   y_p, 2^7 W ticks per count (wrapping; differences only) */
    int32_t phi_inc[2];         /* the last tick's increment of phi */
    uint32_t phi_ref[2];        /* phi when e_ref was valid */
    int32_t e_ref[2];           /* E: aided tracking error at phi_ref */
    uint32_t ring[SH_AID_SLOTS][2]; /* phi every 2^aid_shift ticks */
    /* link counters */
    uint32_t rx_good, rx_bad, loop_overruns, tx_dropped;
    uint32_t rx_err[SH_RX_NCAUSES];
    /* receiver */
    uint8_t rx_buf[SH_MAX_ENCODED_FRAME];
    uint8_t rx_len;
    uint8_t rx_overrun;         /* dropping bytes until the next 0x00 */
    uint8_t tx_seq;
    /* TX ring */
    uint16_t tx_head, tx_tail;  /* head: write index, tail: read index */
    uint8_t tx_ring[SH_TX_RING];
} sh_core_t;

/* ---------------------------------------------------------------- API (fixed by the plan) */
void   sh_core_init(sh_core_t *c, const uint8_t *saved_page, size_t page_len); /* NULL,0: none */
int    sh_core_set_param(sh_core_t *c, uint16_t id, float value); /* AckResult; host overrides */
void   sh_core_rx(sh_core_t *c, const uint8_t *bytes, size_t n);  /* bytes from the host */
void   sh_core_step(sh_core_t *c, const sh_sensors_t *s, sh_drive_t *out); /* one tick */
size_t sh_core_tx(sh_core_t *c, uint8_t *out, size_t cap);        /* drain bytes to the host */
void   sh_core_note_overrun(sh_core_t *c);
/* persistence: the shell does the I/O */
int    sh_core_save_pending(const sh_core_t *c);                 /* 1 after SAVE_PARAMS was accepted */
size_t sh_core_page_image(const sh_core_t *c, uint8_t *out, size_t cap); /* page bytes to write */
void   sh_core_save_done(sh_core_t *c, int ok);                  /* emits the ACK (OK/STORAGE_ERROR) */

/* ---------------------------------------------------------------- read-only accessors */
uint8_t  sh_core_mode(const sh_core_t *c);
uint32_t sh_core_faults(const sh_core_t *c);
uint64_t sh_core_time_us(const sh_core_t *c);
void     sh_core_rates(const sh_core_t *c, float out[6]);      /* p x,y,z, b x,y,z (rad/s) */
int      sh_core_param_get(const sh_core_t *c, uint16_t id, float *value); /* OK/UNKNOWN_PARAM */
uint32_t sh_core_rx_good(const sh_core_t *c);
uint32_t sh_core_rx_bad(const sh_core_t *c);
int      sh_core_calibrating(const sh_core_t *c);
size_t   sh_core_sizeof(void);                                  /* sizeof(sh_core_t) */

/* ---------------------------------------------------------------- protocol helpers (pure) */
uint32_t sh_crc32(const uint8_t *data, size_t n);               /* CRC-32/ISO-HDLC */
size_t   sh_cobs_encode(const uint8_t *in, size_t n, uint8_t *out); /* out: n + 1 + n/254 bytes */
size_t   sh_cobs_decode(const uint8_t *in, size_t n, uint8_t *out, int *ok); /* 0x00-free input */
int16_t  sh_fix16(float x, float inv_scale); /* x*inv_scale (binary32) rounded half away from
                                               zero, saturated +-32767, non-finite -> -32768 */

/* ---------------------------------------------------------------- float32 math (no libm) */
float sh_sqrtf(float x);    /* x >= 0; Newton on the bit-level estimate, <= 1 ulp */
float sh_rsqrtf(float x);   /* 1/sqrt(x), x > 0; Newton with multiplications only, < 3e-7 rel */
float sh_atanf(float x);    /* any x; range reduction + odd polynomial, |err| < 2e-7 rad */
float sh_cosf(float x);     /* |x| <= 4; even polynomial after reduction, |err| < 2e-7 */

#ifdef __cplusplus
}
#endif
#endif /* SKYHOLD_CORE_H */
