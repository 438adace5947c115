/* skyhold control core: modes, calibration, loops, safety envelope, protocol v2 endpoint.
 *
 * The control laws follow services/plant_emulator/controllers.py and firmware.py (the
 * Python reference) in structure and order, in integer fixed point (the units: the comment
 * block before sh_pilag_t in skyhold_core.h). Parameters, commands and targets stay float32
 * and are converted at their arrival. See skyhold_core.h for the calling rules and
 * /work/plan/v2.md (docs/serial-protocol.md) for the bytes.
 */
#include "skyhold_core.h"
#include "sh_internal.h"
#include "sh_params_gen.h"

#define P(name) (c->p[SH_PI_##name])
#define FIRMWARE_VERSION 0x0200u
#define HOST_MSG_MIN_RAW 7u

#define TX_MASK (SH_TX_RING - 1u)
_Static_assert((SH_TX_RING & TX_MASK) == 0u, "SH_TX_RING must be a power of two");
static int is_active(uint8_t m) { return m == SH_MANUAL || m == SH_STABILISE || m == SH_TRACK; }

/* ------------------------------------------------------------------ parameter table */
static int param_index(uint16_t id)
{
    for (unsigned i = 0; i < SH_NPARAMS; i++)
        if (sh_param_table[i].id == id) return (int)i;
    return -1;
}

/* AckResult of setting table entry i to value (read_only ignored here) */
/* -0.0 stored as +0.0, so a bound or gain of "zero" never carries a sign bit */
static float param_norm(float v) { return sh_mag(v) == 0u ? 0.0f : v; }

static int param_check(unsigned i, float value)
{
    const sh_param_spec_t *s = &sh_param_table[i];
    if (!sh_isfinite(value)) return SH_NOT_FINITE;
    if (!(value >= s->min && value <= s->max)) return SH_OUT_OF_RANGE;
    if (s->type != SH_PT_FLOAT && (float)(int32_t)value != value) return SH_OUT_OF_RANGE;
    return SH_OK;
}

/* ------------------------------------------------------------------ controllers */
/* finite x x 2^q, rounded half away from zero, saturated to +-(2^31-1), on the bits (no
 * float operation): |x| = m 2^(e-150) with the 24-bit mantissa m */
static int32_t f2fix(float x, int q)
{
    uint32_t b = sh_bits(x), e = (b >> 23) & 0xFFu;
    uint32_t m = (b & 0x7FFFFFu) | 0x800000u;
    int sh = (int)e - 150 + q;
    uint32_t r;
    if (e == 0u || sh < -25) r = 0u;                 /* zero, subnormal or < 2^-1 */
    else if (sh >= 8) r = 0x7FFFFFFFu;               /* >= 2^31 */
    else if (sh >= 0) r = m << sh;
    else r = ((m >> (-sh - 1)) + 1u) >> 1;
    if (r > 0x7FFFFFFFu) r = 0x7FFFFFFFu;
    return (b & 0x80000000u) ? -(int32_t)r : (int32_t)r;
}

int32_t sh_f2q(float x, float scale) { return f2fix(x * scale, 0); }

/* Tustin lag w/(s+w): y = b (x + x1) - a y1, b and a in Q30 */
static void lag_design(float w, float t, int32_t *b, int32_t *a)
{
    float k = w * t / 2.0f;
    *b = sh_f2q(k / (1.0f + k), 1073741824.0f);
    *a = sh_f2q((k - 1.0f) / (1.0f + k), 1073741824.0f);
}

static void pilag_reset(sh_pilag_t *s) { s->xi = 0; s->e1 = 0; s->p1 = 0; s->y1 = 0; }

/* p = kp e + xi in D (xi is D x 2^8) */
SH_INLINE int32_t pilag_p(const sh_pilag_t *s, int32_t e, int32_t xi)
{
    return sh_rshr((int64_t)s->kp * e + ((int64_t)xi << (SH_QG - 8)), SH_QG);
}

/* e in W, limit in D, xi_limit in XI. block: +1 positive output refused (at the + travel
 * limit), -1 negative, 0 none; a refused output is 0 with the integrator held, like the
 * conditional integration at the limit. */
static int32_t pilag_step(sh_pilag_t *s, int32_t e, int32_t limit, int32_t xi_limit, int block)
{
    /* ki T/2 (Q23, D per W) x (e + e1) -> XI = D x 2^8: shift 23 - 8 */
    int64_t xw = (int64_t)s->xi
                 + (((int64_t)s->ki_half * ((int64_t)e + s->e1) + (1 << 14)) >> (SH_QG - 8));
    int32_t xi = xw > xi_limit ? xi_limit : (xw < -xi_limit ? -xi_limit : (int32_t)xw);
    int32_t p = pilag_p(s, e, xi);
    int32_t y = sh_rshr((int64_t)s->lb * ((int64_t)p + s->p1) - (int64_t)s->la * s->y1, SH_QL);
    if (sh_abs32(y) > limit) {
        y = y > 0 ? limit : -limit;
        if ((e > 0) == (y > 0)) { xi = s->xi; p = pilag_p(s, e, xi); }
    }
    if ((block > 0 && y > 0) || (block < 0 && y < 0)) {
        y = 0;
        xi = s->xi;
        p = pilag_p(s, e, xi);
    }
    s->xi = xi; s->e1 = e; s->p1 = p; s->y1 = y;
    return y;
}

static void plag_reset(sh_plag_t *s, int32_t v) { s->x1 = v; s->y1 = v; }

/* e in E, output and limit in W */
static int32_t plag_step(sh_plag_t *s, int32_t e, int32_t limit)
{
    int32_t y = sh_rshr((int64_t)s->lb * ((int64_t)e + s->x1) - (int64_t)s->la * s->y1, SH_QL);
    s->x1 = e; s->y1 = y;
    return sh_clamp32(sh_rshr((int64_t)s->k * y, SH_QG), limit);
}

/* a / b x scale in fixed point; b = 0 (a step, no ramp): the largest gain */
static int32_t ramp_gain(float a, float b, float scale)
{
    if (!sh_pos(a)) return 0;
    if (!sh_pos(b)) return 0x7FFFFFFF;
    return sh_f2q(a / b, scale);
}

/* the skyhold elements (#16): friction, dead-time and base-rate feed-forward, gyro aid,
 * tracking integral. Their laws and the derivation of the defaults: firmware/core/README.md */
static void apply_skyhold(sh_core_t *c, float gdw, float gwe)
{
    float t = c->period;
    float band = P(fric_comp_band_rad_s);
    c->fric_max[0] = sh_f2q(P(fric_comp_yaw_duty), SH_D_PER_DUTY);
    c->fric_max[1] = sh_f2q(P(fric_comp_pitch_duty), SH_D_PER_DUTY);
    c->fric_gain[0] = ramp_gain(P(fric_comp_yaw_duty), band, gdw);
    c->fric_gain[1] = ramp_gain(P(fric_comp_pitch_duty), band, gdw);
    c->dt_max = sh_f2q(P(deadtime_comp_duty), SH_D_PER_DUTY);
    c->dt_gain = ramp_gain(P(deadtime_comp_duty), P(deadtime_band_duty), 8388608.0f);
    c->ff_gain[0] = sh_f2q(P(base_ff_gain) * P(ff_duty_per_rad_s_yaw), gdw);
    c->ff_gain[1] = sh_f2q(P(base_ff_gain) * P(ff_duty_per_rad_s_pitch), gdw);
    c->comp_on = (c->fric_max[0] | c->fric_max[1] | c->dt_max | c->ff_gain[0] | c->ff_gain[1]) != 0;
    /* tracking integrators in W x 16: ki T (W per E) x 16 in Q23 */
    c->ti_k[0] = sh_f2q(P(track_yaw_ki) * t * 16.0f, gwe);
    c->ti_k[1] = sh_f2q(P(track_pitch_ki) * t * 16.0f, gwe);
    c->ti_lim = sh_f2q(P(track_i_limit_rad_s) * 16.0f, SH_W_PER_RAD_S);
    /* braking curves: a / kp^2 (E) and 2 a in (W / 2^13)^2 per E, Q16 (off without a or kp) */
    {
        const float a[2] = {P(track_yaw_decel_rad_s2), P(track_pitch_decel_rad_s2)};
        const float kp[2] = {P(track_yaw_kp), P(track_pitch_kp)};
        const float w13 = SH_W_PER_RAD_S / 8192.0f;
        for (int i = 0; i < 2; i++) {
            /* the error at which kp e alone is the integrator's whole clamp */
            c->ti_e[i] = sh_pos(kp[i]) ? sh_f2q(P(track_i_limit_rad_s) / kp[i], SH_E_PER_RAD)
                                       : 0x7FFFFFFF;
            int on = sh_pos(a[i]) && sh_pos(kp[i]);
            c->brake_e[i] = on ? sh_f2q(a[i] / (kp[i] * kp[i]), SH_E_PER_RAD) : 0;
            c->brake_g[i] = on ? sh_f2q(2.0f * a[i] * (w13 * w13 / SH_E_PER_RAD), 65536.0f) : 0;
        }
        /* yaw's e_l shrinks with cos(theta): its smallest inside the hard travel limit */
        float th = P(theta_limit_rad) + P(limit_zone_rad);
        float cmin = th < 1.5707963f ? sh_cosf(th) : 0.0f;
        c->brake_emin = c->brake_g[0] ? sh_f2q(a[0] / (kp[0] * kp[0]) * cmin, SH_E_PER_RAD) : 0;
    }
    /* gyro aid: one phi count is 2^7 W ticks = 2^7 x T E per W (Q24) */
    c->aid_k = sh_f2q(128.0f * SH_E_PER_RAD / SH_W_PER_RAD_S * t, 16777216.0f);
    /* ring slots of 2^s ticks, s the smallest with 127 slots >= target_max_age_ms */
    uint32_t age_ticks = ((uint32_t)P(target_max_age_ms) * c->rate_hz + 999u) / 1000u;
    uint8_t s = 0;
    while ((127u << s) < age_ticks && s < 15u) s++;
    if (s != c->aid_shift) { c->aid_shift = s; c->ring_fill = 0; c->slot_count = 0; }
    uint8_t aid = P(gyro_aid) >= 0.5f;
    if (aid && !c->aid_on) {  /* switched on live: start from the error now */
        for (int i = 0; i < 2; i++) { c->e_ref[i] = c->track_err[i]; c->phi_ref[i] = c->phi[i]; }
    }
    c->aid_on = aid;
}

/* everything derived from parameters; states are kept (gains apply from the next tick,
 * the integrators keep their duty: a gain change is bumpless) */
static void apply_params(sh_core_t *c)
{
    const float gdw = SH_D_PER_DUTY / SH_W_PER_RAD_S * 8388608.0f;  /* Q23 D per W */
    const float gwe = SH_W_PER_RAD_S / SH_E_PER_RAD * 8388608.0f;   /* Q23 W per E */
    const float gwa = SH_W_PER_RAD_S / SH_A_PER_RAD * 8388608.0f;   /* Q23 W per A */
    float t = c->period;
    sh_pilag_t *r = c->rate_ctl;
    r[0].kp = sh_f2q(P(rate_yaw_kp), gdw);
    r[0].ki_half = sh_f2q(P(rate_yaw_kp) * P(rate_yaw_wi) * t / 2.0f, gdw);
    lag_design(P(rate_yaw_wlag), t, &r[0].lb, &r[0].la);
    r[1].kp = sh_f2q(P(rate_pitch_kp), gdw);
    r[1].ki_half = sh_f2q(P(rate_pitch_kp) * P(rate_pitch_wi) * t / 2.0f, gdw);
    lag_design(P(rate_pitch_wlag), t, &r[1].lb, &r[1].la);
    c->track_ctl[0].k = sh_f2q(P(track_yaw_kp), gwe);
    lag_design(P(track_yaw_wlag), t, &c->track_ctl[0].lb, &c->track_ctl[0].la);
    c->track_ctl[1].k = sh_f2q(P(track_pitch_kp), gwe);
    lag_design(P(track_pitch_wlag), t, &c->track_ctl[1].lb, &c->track_ctl[1].la);
    /* psi = (counts - zero) / counts_per_rad = ((counts - zero) x 2^16) x (A per count x
     * 2^8) / 2^24; A per count <= 4.1e7 (counts_per_rad >= 1), so pot_k is an int64 */
    float apc = SH_A_PER_RAD / P(pot_counts_per_rad);
    c->pot_k = apc * 256.0f < 2147483520.0f ? (int64_t)sh_f2q(apc, 256.0f)
                                            : (int64_t)sh_f2q(apc, 1.0f) * 256;
    c->pot_zero[0] = sh_f2q(P(pot_yaw_zero_counts), 65536.0f);
    c->pot_zero[1] = sh_f2q(P(pot_pitch_zero_counts), 65536.0f);
    c->tel_div = (uint32_t)P(telemetry_divider);
    c->watchdog_us = (uint32_t)P(watchdog_ms) * 1000u;
    c->target_timeout_us = (uint32_t)P(target_timeout_ms) * 1000u;
    c->lim[0] = sh_f2q(P(psi_limit_rad), SH_A_PER_RAD);
    c->lim[1] = sh_f2q(P(theta_limit_rad), SH_A_PER_RAD);
    int32_t zone = sh_f2q(P(limit_zone_rad), SH_A_PER_RAD);
    for (int i = 0; i < 2; i++) { c->hard[i] = c->lim[i] + zone; c->zone_start[i] = c->lim[i] - zone; }
    c->pos_kp = sh_f2q(P(pos_kp), gwa);
    c->pos_rate_max = sh_f2q(P(pos_rate_max), SH_W_PER_RAD_S);
    c->rate_cmd_max = sh_f2q(P(rate_cmd_max), SH_W_PER_RAD_S);
    c->duty_max = sh_f2q(P(duty_max), SH_D_PER_DUTY);
    c->xi_limit = sh_f2q(P(integrator_limit), SH_XI_PER_DUTY);
    c->slew_step = sh_f2q(P(duty_slew_per_s) * t, SH_D_PER_DUTY);
    c->secant_on = P(secant_comp) >= 0.5f;
    c->cam_w = 0;  /* the camera geometry may have changed */
    c->max_age_us = (uint32_t)P(target_max_age_ms) * 1000u;
    c->jump_e = sh_f2q(P(target_max_jump_rad), SH_E_PER_RAD);
    apply_skyhold(c, gdw, gwe);
}

static void start_calibration(sh_core_t *c)
{
    uint32_t n = ((uint32_t)P(gyro_cal_ms) * c->rate_hz + 500u) / 1000u;
    c->cal_left = (int32_t)(n < 1u ? 1u : n);
    c->cal_n = 0;
    for (int i = 0; i < 6; i++) c->cal_sum[i] = 0;
    c->faults |= SH_F_GYRO_CALIBRATING;
}

static void set_rate(sh_core_t *c)
{
    c->rate_hz = (uint32_t)P(loop_rate_hz);
    c->period = 1.0f / (float)c->rate_hz;
    c->status_div = c->rate_hz / 10u;
    if (c->status_div == 0u) c->status_div = 1u;
    c->us_step = 1000000u / c->rate_hz;
    c->us_rem_step = 1000000u % c->rate_hz;
    c->tpus_q32 = (uint32_t)(((uint64_t)c->rate_hz << 32) / 1000000u);
}

/* ------------------------------------------------------------------ TX ring and encoders */
static size_t ring_used(const sh_core_t *c)
{
    return (size_t)((c->tx_head - c->tx_tail) & TX_MASK);
}

/* raw: a frame buffer with the payload already at raw + 3 (n bytes) */
static void send_raw(sh_core_t *c, uint8_t msg_id, uint8_t *raw, size_t n)
{
    uint8_t enc[SH_MAX_ENCODED_FRAME + 1];
    raw[0] = SH_PROTOCOL_VERSION; raw[1] = msg_id; raw[2] = c->tx_seq++;
    sh_put_u32(raw + 3 + n, sh_crc32(raw, 3 + n));
    size_t m = sh_cobs_encode(raw, n + 7u, enc);
    enc[m++] = 0;
    if (SH_TX_RING - 1u - ring_used(c) < m) { c->tx_dropped++; return; }
    uint32_t h = c->tx_head;
    size_t first = SH_TX_RING - h;          /* contiguous room up to the ring's end */
    if (first > m) first = m;
    memcpy(c->tx_ring + h, enc, first);
    memcpy(c->tx_ring, enc + first, m - first);
    c->tx_head = (uint16_t)((h + m) & TX_MASK);
}

static void send(sh_core_t *c, uint8_t msg_id, const uint8_t *payload, size_t n)
{
    uint8_t raw[SH_MAX_RAW_FRAME];
    memcpy(raw + 3, payload, n);
    send_raw(c, msg_id, raw, n);
}

static void send_ack(sh_core_t *c, uint16_t request_id, uint8_t code, uint8_t result)
{
    uint8_t b[4];
    sh_put_u16(b, request_id); b[2] = code; b[3] = result;
    send(c, SH_MSG_ACK, b, sizeof b);
}

static void send_param_value(sh_core_t *c, uint16_t request_id, uint16_t id, uint8_t result)
{
    uint8_t b[17];
    int i = param_index(id);
    float nan = __builtin_nanf("");
    sh_put_u16(b, request_id); sh_put_u16(b + 2, id); b[4] = result;
    sh_put_f32(b + 5, i < 0 ? nan : c->p[i]);
    sh_put_f32(b + 9, i < 0 ? nan : sh_param_table[i].min);
    sh_put_f32(b + 13, i < 0 ? nan : sh_param_table[i].max);
    send(c, SH_MSG_PARAM_VALUE, b, sizeof b);
}

/* f: psi, theta, rates[6], rate_cmd[2], duty[2], track_err[2] in wire counts */
void sh_send_telemetry(sh_core_t *c, const int16_t f[14])
{
    uint8_t raw[SH_MAX_RAW_FRAME];
    uint8_t *b = raw + 3;
    sh_put_u32(b, (uint32_t)c->time_us);
    b[4] = c->mode; b[5] = (uint8_t)c->faults;
    for (int i = 0; i < 14; i++) sh_put_i16(b + 6 + 2 * i, f[i]);
    send_raw(c, SH_MSG_TELEMETRY, raw, 34);
}

/* straight from the fixed-point state: shifts only (the units are the wire units x 2^s) */
void sh_emit_telemetry(sh_core_t *c)
{
    int16_t f[14];
    f[0] = sh_tel16(c->psi, SH_A_SHIFT);
    f[1] = sh_tel16(c->theta, SH_A_SHIFT);
    for (int i = 0; i < 6; i++) f[2 + i] = sh_tel16(c->rates[i], SH_W_SHIFT);
    f[8] = sh_tel16(c->rate_cmd[0], SH_W_SHIFT);
    f[9] = sh_tel16(c->rate_cmd[1], SH_W_SHIFT);
    f[10] = sh_tel16(c->duty[0], SH_D_SHIFT);
    f[11] = sh_tel16(c->duty[1], SH_D_SHIFT);
    f[12] = c->target_valid ? sh_tel16(c->track_err[0], SH_E_SHIFT) : (int16_t)-32768;
    f[13] = c->target_valid ? sh_tel16(c->track_err[1], SH_E_SHIFT) : (int16_t)-32768;
    sh_send_telemetry(c, f);
}

void sh_send_status(sh_core_t *c, const int16_t pos_cmd[2])
{
    uint8_t raw[SH_MAX_RAW_FRAME];
    uint8_t *b = raw + 3;
    sh_put_u32(b, (uint32_t)c->time_us);
    b[4] = c->mode; b[5] = SH_PROTOCOL_VERSION;
    sh_put_u16(b + 6, (uint16_t)P(firmware_version));
    sh_put_u32(b + 8, c->faults);
    sh_put_u16(b + 12, (uint16_t)c->rate_hz);
    sh_put_u32(b + 14, c->loop_overruns);
    sh_put_u32(b + 18, c->rx_good);
    sh_put_u32(b + 22, c->rx_bad);
    sh_put_u16(b + 26, (uint16_t)P(watchdog_ms));
    sh_put_i16(b + 28, pos_cmd[0]);
    sh_put_i16(b + 30, pos_cmd[1]);
    b[32] = c->params_source;
    sh_put_u32(b + 33, c->targets_rejected);
    send_raw(c, SH_MSG_STATUS, raw, 37);
}

void sh_emit_status(sh_core_t *c)
{
    int16_t pos[2] = {sh_tel16(c->pos_cmd[0], SH_A_SHIFT), sh_tel16(c->pos_cmd[1], SH_A_SHIFT)};
    sh_send_status(c, pos);
}

/* ------------------------------------------------------------------ persistence */
static int load_page(sh_core_t *c, const uint8_t *pg, size_t n)
{
    if (pg == NULL || n == 0u) return SH_SRC_DEFAULTS;
    if (n >= 4u && sh_get_u32(pg) == 0xFFFFFFFFu) return SH_SRC_DEFAULTS; /* erased flash */
    if (n < 12u || sh_get_u32(pg) != SH_PAGE_MAGIC || sh_get_u16(pg + 4) != SH_PAGE_LAYOUT)
        return SH_SRC_INVALID;
    size_t count = sh_get_u16(pg + 6);
    size_t body = 8u + 6u * count;
    if (body + 4u > n || body + 4u > SH_PAGE_SIZE) return SH_SRC_INVALID;
    if (sh_crc32(pg, body) != sh_get_u32(pg + body)) return SH_SRC_INVALID;
    for (size_t k = 0; k < count; k++) {
        const uint8_t *e = pg + 8u + 6u * k;
        int i = param_index(sh_get_u16(e));
        float v = sh_get_f32(e + 2);
        /* unknown ids (an older/newer layout of the table), read-only params and values
         * outside today's bounds keep their defaults */
        if (i >= 0 && !sh_param_table[i].read_only && param_check((unsigned)i, v) == SH_OK)
            c->p[i] = param_norm(v);
    }
    return SH_SRC_SAVED;
}

size_t sh_core_page_image(const sh_core_t *c, uint8_t *out, size_t cap)
{
    size_t count = 0, o = 8;
    for (unsigned i = 0; i < SH_NPARAMS; i++) {
        if (sh_param_table[i].read_only) continue;
        if (o + 6u + 4u > cap) return 0;
        sh_put_u16(out + o, sh_param_table[i].id);
        sh_put_f32(out + o + 2, c->p[i]);
        o += 6u; count++;
    }
    if (cap < 12u) return 0;
    sh_put_u32(out, SH_PAGE_MAGIC);
    sh_put_u16(out + 4, SH_PAGE_LAYOUT);
    sh_put_u16(out + 6, (uint16_t)count);
    sh_put_u32(out + o, sh_crc32(out, o));
    return o + 4u;
}

int sh_core_save_pending(const sh_core_t *c) { return c->save_pending; }

void sh_core_save_done(sh_core_t *c, int ok)
{
    if (!c->save_pending) return;
    c->save_pending = 0;
    send_ack(c, c->save_request_id, SH_CMD_SAVE_PARAMS, ok ? SH_OK : SH_STORAGE_ERROR);
}

/* ------------------------------------------------------------------ init and params */
void sh_core_init(sh_core_t *c, const uint8_t *saved_page, size_t page_len)
{
    memset(c, 0, sizeof *c);
    for (unsigned i = 0; i < SH_NPARAMS; i++) c->p[i] = sh_param_table[i].def;
    c->params_source = (uint8_t)load_page(c, saved_page, page_len);
    set_rate(c);
    apply_params(c);
    c->mode = SH_IDLE;
    c->faults = SH_F_WATCHDOG;  /* until the first valid host frame */
    start_calibration(c);
}

int sh_core_set_param(sh_core_t *c, uint16_t id, float value)
{
    int i = param_index(id);
    if (i < 0) return SH_UNKNOWN_PARAM;
    int r = param_check((unsigned)i, value);
    if (r != SH_OK) return r;
    c->p[i] = param_norm(value);
    if (i == (int)SH_PI_loop_rate_hz || i == (int)SH_PI_gyro_cal_ms) {
        set_rate(c);             /* host overrides: meant before the first step */
        if (c->faults & SH_F_GYRO_CALIBRATING) start_calibration(c);
    }
    apply_params(c);
    return SH_OK;
}

/* ------------------------------------------------------------------ host messages */
static void enter(sh_core_t *c, uint8_t mode)
{
    uint8_t previous = c->mode;
    c->mode = mode;
    c->motors_off = 0;
    if (previous == SH_IDLE || mode == SH_IDLE) { pilag_reset(&c->rate_ctl[0]); pilag_reset(&c->rate_ctl[1]); }
    if (mode == SH_MANUAL) { c->pos_cmd[0] = c->psi; c->pos_cmd[1] = c->theta; }
    if (mode == SH_STABILISE) { c->rate_sp[0] = 0; c->rate_sp[1] = 0; }
    if (mode == SH_TRACK) c->target_valid = 0;
}

static uint8_t command(sh_core_t *c, uint8_t code, uint8_t mode, float a, float b)
{
    int cal = (c->faults & SH_F_GYRO_CALIBRATING) != 0u;
    switch (code) {
    case SH_CMD_SET_MODE:
        if (mode > SH_SAFE) return SH_OUT_OF_RANGE;
        if (mode == SH_SAFE) return SH_BAD_STATE;
        /* a latched sensor/limit fault would put an active mode back in SAFE at the next
         * tick: refused, so that OK means the mode is in force (SET_MODE IDLE clears it) */
        if (mode != SH_IDLE && c->latched) return SH_BAD_STATE;
        if (mode != SH_IDLE && cal) return SH_BUSY;
        if (mode == SH_IDLE) c->latched = 0u;  /* clears a sensor/limit fault */
        if (mode != c->mode) enter(c, mode);
        return SH_OK;
    case SH_CMD_SET_POSITION:
        if (!sh_isfinite(a) || !sh_isfinite(b)) return SH_NOT_FINITE;
        if (sh_mag(a) > sh_mag(P(psi_limit_rad)) || sh_mag(b) > sh_mag(P(theta_limit_rad)))
            return SH_OUT_OF_RANGE;
        if (c->mode == SH_SAFE || c->latched) return SH_BAD_STATE;
        if (cal) return SH_BUSY;
        if (c->mode != SH_MANUAL) enter(c, SH_MANUAL);
        c->pos_cmd[0] = sh_f2q(a, SH_A_PER_RAD); c->pos_cmd[1] = sh_f2q(b, SH_A_PER_RAD);
        return SH_OK;
    case SH_CMD_SET_RATE:
        if (!sh_isfinite(a) || !sh_isfinite(b)) return SH_NOT_FINITE;
        if (sh_mag(a) > sh_mag(P(rate_cmd_max)) || sh_mag(b) > sh_mag(P(rate_cmd_max)))
            return SH_OUT_OF_RANGE;
        if (c->mode == SH_SAFE) return SH_BAD_STATE;
        if (cal) return SH_BUSY;
        c->rate_sp[0] = sh_f2q(a, SH_W_PER_RAD_S); c->rate_sp[1] = sh_f2q(b, SH_W_PER_RAD_S);
        return SH_OK;
    case SH_CMD_CALIBRATE_GYRO:
        if (c->mode != SH_IDLE) return SH_BAD_STATE;
        start_calibration(c);
        return SH_OK;
    case SH_CMD_SAVE_PARAMS:
        if (c->mode != SH_IDLE) return SH_BAD_STATE;
        if (cal || c->save_pending) return SH_BUSY;
        c->save_pending = 1;
        return 0xFFu;  /* ACK when the shell has written the page */
    default:
        return SH_UNKNOWN_COMMAND;
    }
}

/* ------------------------------------------------------------------ gyro aid */
/* a phi difference (2^7 W ticks) -> E; |d| < 2^31 counts = 2.2 rad */
SH_INLINE int32_t phi_to_e(const sh_core_t *c, uint32_t d)
{
    return sh_rshr((int64_t)(int32_t)d * c->aid_k, 24);
}

/* phi of axis i, back (ticks x 2^8) before now: the last tick's rate inside the newest
 * slot, linear between the ring's slots, the oldest slot beyond the ring's fill (an empty
 * ring, just restarted: no older history, the platform taken as still before it) */
static uint32_t phi_back(const sh_core_t *c, int i, uint32_t back)
{
    uint32_t now = c->phi[i];
    uint32_t h_age = (uint32_t)c->slot_count << 8;   /* < 2^(8 + 15) */
    if (c->ring_fill == 0u || back <= h_age) {
        if (back > h_age) back = h_age;
        return now - (uint32_t)(int32_t)(((int64_t)c->phi_inc[i] * back) >> 8);
    }
    int sh = 8 + c->aid_shift;
    uint32_t b = back - h_age;
    uint32_t k = b >> sh, f = b & ((1u << sh) - 1u);
    uint32_t head = c->ring_head;
    if (k + 1u >= c->ring_fill) return c->ring[(head - (c->ring_fill - 1u)) & (SH_AID_SLOTS - 1u)][i];
    uint32_t p0 = c->ring[(head - k) & (SH_AID_SLOTS - 1u)][i];
    uint32_t p1 = c->ring[(head - k - 1u) & (SH_AID_SLOTS - 1u)][i];
    return p0 - (uint32_t)(int32_t)(((int64_t)(int32_t)(p0 - p1) * f) >> sh);
}

/* every tick: integrate the platform LOS rates (W, yaw about z_p, pitch about y_p), store
 * a ring slot every 2^aid_shift ticks, and carry the aided error to now */
static void aid_tick(sh_core_t *c, int32_t wpz, int32_t wpy)
{
    c->phi_inc[0] = (wpz + 64) >> 7;
    c->phi_inc[1] = (wpy + 64) >> 7;
    c->phi[0] += (uint32_t)c->phi_inc[0];
    c->phi[1] += (uint32_t)c->phi_inc[1];
    if (++c->slot_count >= (1u << c->aid_shift)) {
        c->slot_count = 0;
        c->ring_head = (uint8_t)((c->ring_head + 1u) & (SH_AID_SLOTS - 1u));
        c->ring[c->ring_head][0] = c->phi[0];
        c->ring[c->ring_head][1] = c->phi[1];
        if (c->ring_fill < SH_AID_SLOTS) c->ring_fill++;
    }
    if (c->aid_on && c->target_valid)
        for (int i = 0; i < 2; i++)
            c->track_err[i] = sh_sat32((int64_t)c->e_ref[i] - phi_to_e(c, c->phi[i] - c->phi_ref[i]));
}

static void reject_target(sh_core_t *c)
{
    c->targets_rejected++;
    c->faults |= SH_F_TARGET_REJECTED;
}

/* atan(x) for |x| <= tan(pi/8), Q30 in and out: the Cephes atanf polynomial (as sh_atanf
 * without its range reduction) in fixed point; |error| < 1e-8 rad against sh_atanf's 2e-7 */
static int32_t atan_q30(int32_t x)
{
    int32_t z = sh_rshr((int64_t)x * x, 30);
    int32_t p = 86476423;                                   /* 8.05374449538e-2 */
    p = -149010515 + sh_rshr((int64_t)p * z, 30);           /* -1.38776856032e-1 */
    p = 214509035 + sh_rshr((int64_t)p * z, 30);            /* 1.99777106478e-1 */
    p = -357909816 + sh_rshr((int64_t)p * z, 30);           /* -3.33329491539e-1 */
    p = sh_rshr((int64_t)p * z, 30);
    return x + sh_rshr((int64_t)p * x, 30);
}

/* 1/sqrt(1 + z) for 0 <= z <= 0.1716 (= tan(pi/8)^2), Q30: Taylor seed 1 - z/2 + 3z^2/8
 * (< 2e-3) and two Newton steps y += y (1 - q y^2) / 2 (error squares: < 1e-8) */
static int32_t rsqrt1p_q30(int32_t z)
{
    int32_t q = (1 << 30) + z;
    int32_t y = (1 << 30) - (z >> 1) + sh_rshr((int64_t)3 * sh_rshr((int64_t)z * z, 30), 3);
    for (int k = 0; k < 2; k++) {
        int32_t qy2 = sh_rshr((int64_t)q * sh_rshr((int64_t)y * y, 30), 30);
        y += sh_rshr((int64_t)y * ((1 << 30) - qy2), 31);
    }
    return y;
}

#define TAN_PI_8_Q30 444758426
/* rad (Q30) -> E = rad x 1e5 x 2^12 = Q30 x 100000 / 2^18 (exact) */
SH_INLINE int32_t q30_to_e(int32_t r) { return sh_rshr((int64_t)r * 100000, 18); }

/* pixel -> errors (E) with the pinhole model. The usual geometry (rpp < 2^-9 rad/px and
 * both atan arguments within tan(pi/8): the default camera's half field is 0.07 rad) is in
 * fixed point; anything else takes the float32 path (sh_atanf, sh_rsqrtf). */
static void pixel_errors(sh_core_t *c, float u, float v, uint16_t w, uint16_t h, int32_t e[2])
{
    if (c->cam_w != w) {  /* once per image width and parameter change: one division */
        uint32_t binning = (uint32_t)P(cam_full_width_px) / w;
        if (binning < 1u) binning = 1u;
        c->rpp = P(cam_pixel_pitch_um) * (float)binning / (P(cam_focal_length_mm) * 1e3f);
        c->rpp_q40 = sh_mag(c->rpp) < sh_bits(1.953125e-3f) ? f2fix(c->rpp, 40) : 0;
        c->cam_w = w;
    }
    if (c->rpp_q40 != 0) {
        /* u, v <= 8191 px: Q16 fits; x, y = (u - cx) rpp in Q30 */
        int32_t du = f2fix(u, 16) - ((int32_t)(w - 1u) << 15);
        int32_t dv = f2fix(v, 16) - ((int32_t)(h - 1u) << 15);
        int32_t x = sh_rshr((int64_t)du * c->rpp_q40, 26);
        int32_t y = sh_rshr((int64_t)dv * c->rpp_q40, 26);
        if (sh_abs32(x) <= TAN_PI_8_Q30 && sh_abs32(y) <= TAN_PI_8_Q30) {
            int32_t yp = sh_rshr((int64_t)y * rsqrt1p_q30(sh_rshr((int64_t)x * x, 30)), 30);
            e[0] = q30_to_e(atan_q30(-x));
            e[1] = q30_to_e(atan_q30(yp));   /* = atan2(y, sqrt(1 + x^2)) */
            return;
        }
    }
    float x = (u - (float)(w - 1u) * 0.5f) * c->rpp;
    float y = (v - (float)(h - 1u) * 0.5f) * c->rpp;
    e[0] = sh_f2q(sh_atanf(-x), SH_E_PER_RAD);
    e[1] = sh_f2q(sh_atanf(y * sh_rsqrtf(1.0f + x * x)), SH_E_PER_RAD);
}

static void target(sh_core_t *c, const uint8_t *m)
{
    float u = sh_get_f32(m + 2), v = sh_get_f32(m + 6);
    uint16_t w = sh_get_u16(m + 10), h = sh_get_u16(m + 12);
    uint8_t found = m[14];
    uint32_t age_us = sh_get_u32(m + 15);
    if (!found) {  /* lost: not a rejection */
        c->target_valid = 0;
        c->faults &= ~(uint32_t)SH_F_TARGET_REJECTED;
        return;
    }
    /* the float comparisons on the bit patterns (u, v finite here) */
    if (w < 16u || w > 8192u || h < 16u || h > 8192u || !sh_isfinite(u) || !sh_isfinite(v)
        || sh_neg(u) || sh_neg(v) || sh_lt((float)(w - 1u), u) || sh_lt((float)(h - 1u), v)
        || age_us > c->max_age_us) {
        reject_target(c);
        return;
    }
    int32_t e[2];
    pixel_errors(c, u, v, w, h, e);
    if (c->aid_on) {
        /* carry the error from the capture (age_us before now, in ticks x 2^8; age <=
         * target_max_age_ms <= 1e7 us, so the product fits) to now: minus the platform's
         * rotation since then */
        uint32_t back = (uint32_t)(((uint64_t)age_us * c->tpus_q32) >> 24);
        for (int i = 0; i < 2; i++)
            e[i] = sh_sat32((int64_t)e[i] - phi_to_e(c, c->phi[i] - phi_back(c, i, back)));
        /* the aided error and the propagated estimate are both the LOS error now: the
         * platform's motion is already in both, so only the jump allowance is left */
        if (c->target_valid
            && (sh_abs32(sh_sat32((int64_t)e[0] - c->track_err[0])) > c->jump_e
                || sh_abs32(sh_sat32((int64_t)e[1] - c->track_err[1])) > c->jump_e)) {
            reject_target(c);
            return;
        }
    } else if (c->target_valid) {
        /* |e_new - e_last| > jump + w_max (dt + age), in E: w_max (W) x 3.3308e-6 E per
         * W us (x 2^44 = 58595720), times the microseconds (dt <= timeout, age <= max age,
         * both <= 1e7 us: no overflow) */
        uint64_t t_us = (uint64_t)(uint32_t)(c->time_us - c->target_us) + age_us;
        int64_t we = ((int64_t)c->target_wmax * 58595720) >> 24;     /* E per us x 2^20 */
        int64_t lim = (int64_t)c->jump_e + ((we * (int64_t)t_us) >> 20);
        if ((int64_t)sh_abs32(e[0] - c->track_err[0]) > lim
            || (int64_t)sh_abs32(e[1] - c->track_err[1]) > lim) {
            reject_target(c);
            return;
        }
    }
    c->track_err[0] = e[0]; c->track_err[1] = e[1];
    for (int i = 0; i < 2; i++) { c->e_ref[i] = e[i]; c->phi_ref[i] = c->phi[i]; }
    if (!c->target_valid) {
        plag_reset(&c->track_ctl[0], e[0]);
        plag_reset(&c->track_ctl[1], e[1]);
        c->ti[0] = c->ti[1] = 0;
    }
    c->target_valid = 1;
    c->target_us = c->time_us;
    c->target_wmax = 0;
    c->faults &= ~(uint32_t)SH_F_TARGET_REJECTED;
}

static const uint8_t host_len[] = {
    /* payload sizes of the host->MCU ids, 0 = not accepted at the MCU */
    [SH_MSG_TARGET] = 19, [SH_MSG_COMMAND] = 12, [SH_MSG_PARAM_GET] = 4,
    [SH_MSG_PARAM_SET] = 8, [SH_MSG_HEARTBEAT] = 5, [SH_MSG_TIMESYNC] = 16};

static void rx_reject(sh_core_t *c, int cause)
{
    c->rx_bad++;
    c->rx_err[cause]++;
}

static void handle_frame(sh_core_t *c, const uint8_t *enc, size_t n)
{
    uint8_t raw[SH_MAX_ENCODED_FRAME];
    int ok;
    size_t len = sh_cobs_decode(enc, n, raw, &ok);
    if (!ok) { rx_reject(c, SH_RX_COBS); return; }
    if (len < HOST_MSG_MIN_RAW) { rx_reject(c, SH_RX_SHORT); return; }
    if (sh_crc32(raw, len - 4u) != sh_get_u32(raw + len - 4u)) { rx_reject(c, SH_RX_CRC); return; }
    if (raw[0] != SH_PROTOCOL_VERSION) { rx_reject(c, SH_RX_VERSION); return; }
    uint8_t id = raw[1];
    size_t want = id < sizeof host_len ? host_len[id] : 0u;
    if (want == 0u) { rx_reject(c, SH_RX_UNKNOWN_ID); return; }
    if (len - 7u != want) { rx_reject(c, SH_RX_LENGTH); return; }
    const uint8_t *m = raw + 3;
    if ((id == SH_MSG_TARGET && m[14] > 1u) || (id == SH_MSG_HEARTBEAT && m[4] > 1u)) {
        rx_reject(c, SH_RX_FIELD);
        return;
    }
    c->rx_good++;
    c->last_host_us = c->time_us;
    c->link_seen = 1;
    c->faults &= ~(uint32_t)SH_F_WATCHDOG;  /* clears at the frame (SAFE stays) */
    switch (id) {
    case SH_MSG_TARGET:
        target(c, m);
        break;
    case SH_MSG_COMMAND: {
        uint16_t rid = sh_get_u16(m);
        uint8_t r = command(c, m[2], m[3], sh_get_f32(m + 4), sh_get_f32(m + 8));
        if (r == 0xFFu) c->save_request_id = rid;
        else send_ack(c, rid, m[2], r);
        break;
    }
    case SH_MSG_PARAM_GET: {
        uint16_t pid = sh_get_u16(m + 2);
        send_param_value(c, sh_get_u16(m), pid, param_index(pid) < 0 ? SH_UNKNOWN_PARAM : SH_OK);
        break;
    }
    case SH_MSG_PARAM_SET: {
        uint16_t pid = sh_get_u16(m + 2);
        float v = sh_get_f32(m + 4);
        int i = param_index(pid);
        uint8_t r;
        if (i < 0) r = SH_UNKNOWN_PARAM;
        else if (sh_param_table[i].read_only) r = SH_READ_ONLY;
        else r = (uint8_t)param_check((unsigned)i, v);
        if (r == SH_OK) { c->p[i] = param_norm(v); apply_params(c); }
        send_param_value(c, sh_get_u16(m), pid, r);
        break;
    }
    case SH_MSG_TIMESYNC:
        if (sh_get_u64(m) == 0u) {
            uint8_t b[16];
            sh_put_u64(b, c->time_us * 1000u);
            memcpy(b + 8, m + 8, 8);
            send(c, SH_MSG_TIMESYNC, b, sizeof b);
        }
        break;
    default:  /* HEARTBEAT: feeds the watchdog only */
        break;
    }
}

void sh_core_rx(sh_core_t *c, const uint8_t *bytes, size_t n)
{
    /* the receiver's state in locals (one load/store per call, not per byte) */
    uint32_t len = c->rx_len;
    uint32_t over = c->rx_overrun;
    const uint8_t *end = bytes + n;
    while (bytes < end) {
        uint8_t b = *bytes++;
        if (b == 0u) {
            if (over) over = 0;
            else if (len) handle_frame(c, c->rx_buf, len);
            len = 0;
        } else if (!over) {
            if (len >= SH_MAX_ENCODED_FRAME) {
                rx_reject(c, SH_RX_OVERRUN);
                over = 1;
                len = 0;
            } else {
                c->rx_buf[len++] = b;
            }
        }
    }
    c->rx_len = (uint8_t)len;
    c->rx_overrun = (uint8_t)over;
}

size_t sh_core_tx(sh_core_t *c, uint8_t *out, size_t cap)
{
    uint32_t tail = c->tx_tail, head = c->tx_head;
    size_t avail = (head - tail) & TX_MASK;
    if (avail > cap) avail = cap;
    size_t first = SH_TX_RING - tail;       /* contiguous bytes up to the ring's end */
    if (first > avail) first = avail;
    memcpy(out, c->tx_ring + tail, first);
    memcpy(out + first, c->tx_ring, avail - first);
    c->tx_tail = (uint16_t)((tail + avail) & TX_MASK);
    return avail;
}

void sh_core_note_overrun(sh_core_t *c)
{
    c->loop_overruns++;
    c->faults |= SH_F_LOOP_OVERRUN;
}

/* ------------------------------------------------------------------ the control tick */
static void calibrate(sh_core_t *c, const sh_sensors_t *s)
{
    if ((s->ok & (SH_OK_GYRO_P | SH_OK_GYRO_B)) == (SH_OK_GYRO_P | SH_OK_GYRO_B)) {
        for (int i = 0; i < 3; i++) {
            c->cal_sum[i] += s->gyro_p[i];
            c->cal_sum[i + 3] += s->gyro_b[i];
        }
        c->cal_n++;
    }
    if (--c->cal_left <= 0) {
        if (c->cal_n == 0) { start_calibration(c); return; }  /* no good sample: again */
        /* bias in W = round(2^14 sum / n), half away from zero (once per calibration) */
        for (int i = 0; i < 6; i++) {
            int32_t sum = c->cal_sum[i];
            uint64_t m = (uint64_t)(sum < 0 ? -(int64_t)sum : (int64_t)sum) << SH_W_SHIFT;
            int32_t b = (int32_t)((m + (uint32_t)c->cal_n / 2u) / (uint32_t)c->cal_n);
            c->bias[i] = sum < 0 ? -b : b;
        }
        c->faults &= ~(uint32_t)SH_F_GYRO_CALIBRATING;
        c->ring_fill = 0;  /* the ring held uncorrected rates */
    }
}

static void outputs(sh_core_t *c)
{
    if (++c->tel_count >= c->tel_div) { c->tel_count = 0; sh_emit_telemetry(c); }
    if (++c->status_count >= c->status_div) { c->status_count = 0; sh_emit_status(c); }
}

/* +1: at/past the + limit (positive duty refused), -1 at/past the - limit, 0 inside */
static int at_limit(int32_t angle, int32_t lim)
{
    return angle >= lim ? 1 : (angle <= -lim ? -1 : 0);
}

/* braking zone: the reference (W) toward the limit is at most pos_kp x the distance left */
static int32_t brake(const sh_core_t *c, int32_t ref, int32_t angle, int axis, uint32_t *faults)
{
    int32_t lim = c->lim[axis], start = c->zone_start[axis];
    if (start < 0 || sh_abs32(angle) > sh_abs32(start)) *faults |= SH_F_ANGLE_LIMIT;
    if (ref > 0 && start < angle) {
        int32_t d = lim - angle;
        int32_t m = d > 0 ? sh_rshr((int64_t)c->pos_kp * d, SH_QG) : 0;
        if (m < ref) ref = m;
    }
    if (ref < 0 && angle < -start) {
        int32_t d = lim + angle;
        int32_t m = d > 0 ? -sh_rshr((int64_t)c->pos_kp * d, SH_QG) : 0;
        if (m > ref) ref = m;
    }
    return ref;
}

/* secant compensation: uy / max(cos(theta), 0.2), uy and the result in D, theta in A.
 * cos by its Taylor series to z^6 (z = theta^2, Q30; error < 1e-9 for |theta| <= acos(0.2)),
 * then one 64-bit division (secant_comp is off by default; measured +1.1k instructions,
 * 3 % of the tick, when on). */
static int32_t secant(int32_t uy, int32_t theta)
{
    static const int32_t cq[7] = {1073741824, -536870912, 44739243, -1491308, 26631, -296, 2};
    int32_t cs;
    int32_t t = sh_rshr((int64_t)sh_abs32(theta) * 13743895, 20);  /* |theta| rad, Q29 */
    if (t >= 735211646) {
        cs = 214748365;                                        /* 0.2 in Q30 */
    } else {
        int32_t z = sh_rshr((int64_t)t * t, 28);               /* Q30 */
        int32_t r = cq[6];
        for (int k = 5; k >= 0; k--) r = cq[k] + sh_rshr((int64_t)r * z, 30);
        cs = r < 214748365 ? 214748365 : r;
    }
    return sh_sat32(((int64_t)uy << 30) / cs);
}

/* ------------------------------------------------------------------ feed-forward trig
 * sin over [0, pi/2] (Q30) and tan over [0, 1.375 rad] (Q25, cos 1.375 = 0.195, the secant
 * clamp's 0.2), 128 steps each, linear interpolation with an 8-bit fraction in unsigned
 * 32-bit products (both tables rise: a step x 255 < 2^32). Worst error 5e-5 (sin) and
 * 2e-4 relative (tan): ample for feed-forward projections. Generated by
 * math.sin(i pi/256) 2^30 and math.tan(i 1.375/128) 2^25. */
static const uint32_t sin_tab[129] = {
    0, 13176464, 26350943, 39521455, 52686014, 65842639, 78989349, 92124163, 105245103,
    118350194, 131437462, 144504935, 157550647, 170572633, 183568930, 196537583, 209476638,
    222384147, 235258165, 248096755, 260897982, 273659918, 286380643, 299058239, 311690799,
    324276419, 336813204, 349299266, 361732726, 374111709, 386434353, 398698801, 410903207,
    423045732, 435124548, 447137835, 459083786, 470960600, 482766489, 494499676, 506158392,
    517740883, 529245404, 540670223, 552013618, 563273883, 574449320, 585538248, 596538995,
    607449906, 618269338, 628995660, 639627258, 650162530, 660599890, 670937767, 681174602,
    691308855, 701339000, 711263525, 721080937, 730789757, 740388522, 749875788, 759250125,
    768510122, 777654384, 786681534, 795590213, 804379079, 813046808, 821592095, 830013654,
    838310216, 846480531, 854523370, 862437520, 870221790, 877875009, 885396022, 892783698,
    900036924, 907154608, 914135678, 920979082, 927683790, 934248793, 940673101, 946955747,
    953095785, 959092290, 964944360, 970651112, 976211688, 981625251, 986890984, 992008094,
    996975812, 1001793390, 1006460100, 1010975242, 1015338134, 1019548121, 1023604567,
    1027506862, 1031254418, 1034846671, 1038283080, 1041563127, 1044686319, 1047652185,
    1050460278, 1053110176, 1055601479, 1057933813, 1060106826, 1062120190, 1063973603,
    1065666786, 1067199483, 1068571464, 1069782521, 1070832474, 1071721163, 1072448455,
    1073014240, 1073418433, 1073660973, 1073741824,
};
static const uint32_t tan_tab[129] = {
    0, 360462, 721007, 1081718, 1442680, 1803975, 2165688, 2527902, 2890704, 3254177,
    3618409, 3983485, 4349494, 4716524, 5084664, 5454004, 5824637, 6196654, 6570150,
    6945221, 7321964, 7700477, 8080860, 8463218, 8847653, 9234272, 9623183, 10014499,
    10408332, 10804798, 11204017, 11606110, 12011203, 12419423, 12830902, 13245776,
    13664183, 14086268, 14512176, 14942061, 15376079, 15814390, 16257163, 16704569,
    17156786, 17613998, 18076396, 18544178, 19017547, 19496716, 19981904, 20473340,
    20971260, 21475912, 21987552, 22506446, 23032872, 23567120, 24109491, 24660299,
    25219875, 25788560, 26366714, 26954712, 27552947, 28161830, 28781792, 29413286,
    30056787, 30712792, 31381826, 32064441, 32761215, 33472761, 34199723, 34942780,
    35702650, 36480093, 37275910, 38090951, 38926116, 39782361, 40660697, 41562204,
    42488025, 43439381, 44417572, 45423985, 46460102, 47527507, 48627898, 49763093,
    50935046, 52145855, 53397778, 54693250, 56034899, 57425565, 58868324, 60366511,
    61923749, 63543981, 65231505, 66991018, 68827659, 70747067, 72755438, 74859603,
    77067104, 79386294, 81826447, 84397889, 87112152, 89982157, 93022427, 96249343,
    99681454, 103339848, 107248599, 111435317, 115931822, 120774979, 126007737, 131680443,
    137852502, 144594511, 151991029, 160144205, 169178603,
};

/* table value at x (steps x 2^8), x <= 128 x 2^8 */
SH_INLINE uint32_t tab_at(const uint32_t *t, uint32_t x)
{
    uint32_t i = x >> 8, f = x & 255u;
    return i >= 128u ? t[128] : t[i] + (((t[i + 1] - t[i]) * f) >> 8);
}

/* sin and cos (Q30) of an angle a (A); |a| is saturated at 2^27 A (3.3 rad, beyond every
 * travel limit: SAFE) so that (|a| >> 9) x 8545 fits 32 bits */
static void sincos_a(int32_t a, int32_t *sn, int32_t *cs)
{
    uint32_t m = (uint32_t)sh_abs32(a);
    if (m > (1u << 27)) m = 1u << 27;
    uint32_t x = ((m >> 9) * 8545u) >> 15;   /* table steps x 2^8: 128 steps per pi/2 */
    uint32_t q = (x >> 15) & 3u, r = x & 0x7FFFu;
    int32_t s0 = (int32_t)tab_at(sin_tab, r), c0 = (int32_t)tab_at(sin_tab, 0x8000u - r);
    int32_t s1 = q == 0u ? s0 : (q == 1u ? c0 : (q == 2u ? -s0 : -c0));
    int32_t c1 = q == 0u ? c0 : (q == 1u ? -s0 : (q == 2u ? -c0 : s0));
    *sn = a < 0 ? -s1 : s1;
    *cs = c1;
}

/* tan (Q25) of an angle a (A), |a| clamped at 1.375 rad */
static int32_t tan_a(int32_t a)
{
    uint32_t m = (uint32_t)sh_abs32(a);
    if (m > (1u << 27)) m = 1u << 27;
    uint32_t x = ((m >> 9) * 9761u) >> 15;  /* 128 steps per 1.375 rad, x 2^8 */
    int32_t t = (int32_t)tab_at(tan_tab, x);
    return a < 0 ? -t : t;
}

#define SH_FF_MAX_D 838835   /* 0.1 duty: the base-rate feed-forward's own clamp */

/* Friction, dead-time and base-rate feed-forward on the rate loops' duties u (D), before
 * the duty clamp, the slew limit and the hard clamp toward a travel limit. r: the LOS rate
 * references (W); base_ok: the base gyro is not saturated (else its terms are 0).
 *   joint-rate references from paper eq. 3 (gimbal rate g = R_z(psi)^T w_b):
 *     psi_dot cos(theta) = r_z - (g_x sin(theta) + g_z cos(theta)),  theta_dot = r_y - g_y
 *   friction:  u += fric_max sat(q / band)            (Coulomb, by the reference's sign)
 *   base FF:   u += k_ff x (joint rate cancelling the base on the LOS)
 *              = -k_ff (g_z + g_x tan(theta)) (yaw), -k_ff g_y (pitch); each within 0.1
 *   dead time: u += dt_max sat(u / dt_band)           (against the commanded duty's sign) */
static void compensate(const sh_core_t *c, int32_t u[2], int32_t ry, int32_t rp, int32_t psi,
                       int32_t theta, int base_ok)
{
    int32_t sp, cp, st, ct;
    int32_t wbx = base_ok ? c->rates[3] : 0, wby = base_ok ? c->rates[4] : 0;
    int32_t wbz = base_ok ? c->rates[5] : 0;
    sincos_a(psi, &sp, &cp);
    sincos_a(theta, &st, &ct);
    int32_t gx = sh_rshr((int64_t)wbx * cp + (int64_t)wby * sp, SH_QL);
    int32_t gy = sh_rshr((int64_t)wby * cp - (int64_t)wbx * sp, SH_QL);
    int32_t bz = sh_rshr((int64_t)gx * st + (int64_t)wbz * ct, SH_QL);
    int32_t q[2] = {ry - bz, rp - gy};
    for (int i = 0; i < 2; i++)
        if (c->fric_max[i])
            u[i] += sh_clamp32(sh_rshr((int64_t)c->fric_gain[i] * q[i], SH_QG), c->fric_max[i]);
    if (c->ff_gain[0] | c->ff_gain[1]) {
        int32_t jy = sh_sat32(-((int64_t)wbz + sh_rshr((int64_t)gx * tan_a(theta), 25)));
        u[0] += sh_clamp32(sh_rshr((int64_t)c->ff_gain[0] * jy, SH_QG), SH_FF_MAX_D);
        u[1] += sh_clamp32(sh_rshr(-(int64_t)c->ff_gain[1] * gy, SH_QG), SH_FF_MAX_D);
    }
    if (c->dt_max)
        for (int i = 0; i < 2; i++)
            u[i] += sh_clamp32(sh_rshr((int64_t)c->dt_gain * u[i], SH_QG), c->dt_max);
}

/* floor(sqrt(x)), bit by bit (16 rounds of shifts and compares: no multiply) */
static uint32_t isqrt32(uint32_t x)
{
    uint32_t r = 0, b = 1u << 30;
    while (b > x) b >>= 2;
    while (b) {
        if (x >= r + b) { x -= r + b; r = (r >> 1) + b; }
        else r >>= 1;
        b >>= 2;
    }
    return r;
}

/* The tracking loop's rate limit on axis i (W): rmax, or within the braking curve. A rate
 * r toward the target stops in r^2 / 2a at the deceleration a the motor can hold; kp e asks
 * for more than that beyond |e| = e_l = a / kp^2, so the LOS overshoots (the motor brakes
 * at full duty and cannot follow). Beyond e_l the rate is held within
 * sqrt(2 a (|e| - e_l / 2)): equal to kp |e| with the same slope at e_l (C1), the
 * time-optimal braking curve shifted by e_l / 2 beyond it. Yaw: the LOS turns about z_p at
 * psi_dot cos(theta), so it brakes at a cos(theta) (a is the joint's, at theta = 0; the
 * yaw inertia changes with theta by < 0.5 %). Inside e_l (tracking) a few compares; cos
 * and the square root only on a large error. */
static int32_t brake_lim(const sh_core_t *c, int i, int32_t rmax, int32_t theta)
{
    int32_t e = sh_abs32(c->track_err[i]);
    int32_t el = c->brake_e[i], g = c->brake_g[i];
    if (!g) return rmax;
    if (i == 0) {
        if (e <= c->brake_emin) return rmax;
        int32_t sn, cs;
        sincos_a(theta, &sn, &cs);
        if (cs <= 0) return rmax;  /* beyond a quarter turn: outside every travel limit */
        el = sh_rshr((int64_t)el * cs, 30);
        g = sh_rshr((int64_t)g * cs, 30);
    }
    if (e <= el || g <= 0) return rmax;
    uint64_t v = ((uint64_t)(uint32_t)(e - (el >> 1)) * (uint32_t)g) >> 16;
    uint32_t m = (uint32_t)rmax >> 13;  /* rmax <= 4.3 rad/s: m^2 < 2^32 */
    if (v >= (uint64_t)m * m) return rmax;
    return (int32_t)(isqrt32((uint32_t)v) << 13);
}

/* tracking integral (W x 16) added to the rate reference r (W); conditional integration:
 * integrated only while |e| <= ti_lim / kp (beyond it kp e alone exceeds the integral's
 * whole range: a transient, which would only wind it up), held while the motors saturate
 * or the sum is beyond the rate limit rmax (the clamp or the braking curve) in the
 * error's sign */
static int32_t track_i(sh_core_t *c, int i, int32_t r, int32_t rmax)
{
    int32_t e = c->track_err[i], old = c->ti[i];
    int32_t ti = old;
    if (!(c->faults & SH_F_MOTOR_SATURATED) && sh_abs32(e) <= c->ti_e[i]) {
        int64_t v = (int64_t)old + sh_rshr((int64_t)c->ti_k[i] * e, SH_QG);
        ti = v > c->ti_lim ? c->ti_lim : (v < -c->ti_lim ? -c->ti_lim : (int32_t)v);
    }
    int32_t out = sh_sat32((int64_t)r + sh_rshr(ti, 4));
    if (sh_abs32(out) > rmax && (out > 0) == (e > 0) && sh_abs32(ti) > sh_abs32(old)) {
        ti = old;
        out = sh_sat32((int64_t)r + sh_rshr(ti, 4));
    }
    c->ti[i] = ti;
    return out;
}

void sh_core_step(sh_core_t *c, const sh_sensors_t *s, sh_drive_t *out)
{
    c->tick++;
    c->time_us += c->us_step;
    c->us_rem += c->us_rem_step;
    if (c->us_rem >= c->rate_hz) { c->us_rem -= c->rate_hz; c->time_us++; }
    uint64_t now = c->time_us;

    int calibrating = (c->faults & SH_F_GYRO_CALIBRATING) != 0u;
    if (calibrating) calibrate(c, s);
    uint32_t faults = c->faults;
    int sat = 0, sat_b = 0;
    for (int i = 0; i < 3; i++) {
        c->rates[i] = ((int32_t)s->gyro_p[i] << SH_W_SHIFT) - c->bias[i];
        c->rates[i + 3] = ((int32_t)s->gyro_b[i] << SH_W_SHIFT) - c->bias[i + 3];
        if (s->gyro_p[i] >= 32767 || s->gyro_p[i] <= -32767) sat = 1;
        if (s->gyro_b[i] >= 32767 || s->gyro_b[i] <= -32767) sat_b = 1;
    }
    if (sat | sat_b) faults |= SH_F_GYRO_SATURATED; else faults &= ~(uint32_t)SH_F_GYRO_SATURATED;
    int32_t wpy = c->rates[1], wpz = c->rates[2];
    aid_tick(c, wpz, wpy);
    int32_t psi = sh_rshr((int64_t)(((int32_t)s->pot[0] << 16) - c->pot_zero[0]) * c->pot_k, 24);
    int32_t theta = sh_rshr((int64_t)(((int32_t)s->pot[1] << 16) - c->pot_zero[1]) * c->pot_k, 24);
    c->psi = psi; c->theta = theta;
    {
        int32_t w = sh_abs32(wpy) > sh_abs32(wpz) ? sh_abs32(wpy) : sh_abs32(wpz);
        if (w > c->target_wmax) c->target_wmax = w;
    }

    /* link watchdog */
    if (!c->link_seen || now - c->last_host_us > c->watchdog_us) {
        faults |= SH_F_WATCHDOG;
        if (is_active(c->mode)) c->mode = SH_SAFE;
    } else {
        faults &= ~(uint32_t)SH_F_WATCHDOG;
    }
    /* target timeout: the target is lost (the next one is not jump-checked) */
    if (c->target_valid && now - c->target_us > c->target_timeout_us)
        c->target_valid = 0;

    /* sensor and travel consistency: SAFE with the motors off, latched until SET_MODE IDLE */
    if ((s->ok & SH_OK_ALL) != SH_OK_ALL || s->pot[0] == 0u || s->pot[0] >= 4095u
        || s->pot[1] == 0u || s->pot[1] >= 4095u)
        c->latched |= SH_F_SENSOR_ERROR;
    if (sh_abs32(psi) > c->hard[0] || sh_abs32(theta) > c->hard[1])
        c->latched |= SH_F_SENSOR_ERROR | SH_F_ANGLE_LIMIT;
    if (c->latched && c->mode != SH_IDLE && !(c->mode == SH_SAFE && c->motors_off)) {
        c->mode = SH_SAFE;
        c->motors_off = 1;
    }
    faults &= ~(uint32_t)(SH_F_ANGLE_LIMIT | SH_F_RATE_LIMIT | SH_F_SENSOR_ERROR);
    faults |= c->latched;

    uint8_t mode = c->mode;
    if (mode == SH_IDLE || calibrating || (mode == SH_SAFE && c->motors_off)) {
        c->faults = faults & ~(uint32_t)(SH_F_MOTOR_SATURATED | SH_F_TARGET_LOST);
        pilag_reset(&c->rate_ctl[0]); pilag_reset(&c->rate_ctl[1]);
        c->rate_cmd[0] = c->rate_cmd[1] = 0;
        c->duty[0] = c->duty[1] = 0;
        out->duty[0] = out->duty[1] = 0.0f;
        outputs(c);
        return;
    }

    /* outer loops -> LOS rate references in W (yaw about z_p, pitch about y_p) */
    int32_t ry, rp;
    int32_t rmax = c->rate_cmd_max;
    if (mode == SH_MANUAL) {
        ry = sh_clamp32(sh_rshr((int64_t)c->pos_kp * ((int64_t)c->pos_cmd[0] - psi), SH_QG),
                        c->pos_rate_max);
        rp = sh_clamp32(sh_rshr((int64_t)c->pos_kp * ((int64_t)c->pos_cmd[1] - theta), SH_QG),
                        c->pos_rate_max);
        faults &= ~(uint32_t)SH_F_TARGET_LOST;
    } else if (mode == SH_STABILISE) {
        ry = c->rate_sp[0]; rp = c->rate_sp[1];
        faults &= ~(uint32_t)SH_F_TARGET_LOST;
    } else if (mode == SH_TRACK) {
        if (c->target_valid) {
            int32_t ly = brake_lim(c, 0, rmax, theta), lp = brake_lim(c, 1, rmax, theta);
            ry = plag_step(&c->track_ctl[0], c->track_err[0], ly);
            rp = plag_step(&c->track_ctl[1], c->track_err[1], lp);
            if (c->ti_k[0]) ry = track_i(c, 0, ry, ly);
            if (c->ti_k[1]) rp = track_i(c, 1, rp, lp);
            if (ly < rmax) ry = sh_clamp32(ry, ly);  /* on the braking curve: the sum too */
            if (lp < rmax) rp = sh_clamp32(rp, lp);
            faults &= ~(uint32_t)SH_F_TARGET_LOST;
        } else {  /* no target: hold the inertial LOS */
            plag_reset(&c->track_ctl[0], 0); plag_reset(&c->track_ctl[1], 0);
            c->ti[0] = c->ti[1] = 0;
            ry = rp = 0;
            faults |= SH_F_TARGET_LOST;
        }
    } else {  /* SAFE on the watchdog: hold the inertial LOS on the gyros */
        ry = rp = 0;
        faults &= ~(uint32_t)SH_F_TARGET_LOST;
    }

    /* travel limits: braking zone on the references, then the rate clamp */
    ry = brake(c, ry, psi, 0, &faults);
    rp = brake(c, rp, theta, 1, &faults);
    if (sh_abs32(ry) > rmax || sh_abs32(rp) > rmax) faults |= SH_F_RATE_LIMIT;
    ry = sh_clamp32(ry, rmax); rp = sh_clamp32(rp, rmax);
    c->rate_cmd[0] = ry; c->rate_cmd[1] = rp;

    /* inner PI + lag rate loops on the platform gyro (errors in W, duties in D) */
    int32_t dmax = c->duty_max, ilim = c->xi_limit;
    int by = at_limit(psi, c->lim[0]), bp = at_limit(theta, c->lim[1]);
    int32_t uy = pilag_step(&c->rate_ctl[0], ry - wpz, dmax, ilim, by);
    int32_t up = pilag_step(&c->rate_ctl[1], rp - wpy, dmax, ilim, bp);
    if (c->secant_on)  /* yaw torque acts about z_g: z_p sees cos(theta) of it */
        uy = sh_clamp32(secant(uy, theta), dmax);
    if (c->comp_on) {  /* feed-forwards (each bounded), then the sum within duty_max */
        int32_t u[2] = {uy, up};
        compensate(c, u, ry, rp, psi, theta, !sat_b);
        uy = sh_clamp32(u[0], dmax);
        up = sh_clamp32(u[1], dmax);
    }
    if (sh_abs32(uy) >= dmax || sh_abs32(up) >= dmax) faults |= SH_F_MOTOR_SATURATED;
    else faults &= ~(uint32_t)SH_F_MOTOR_SATURATED;
    /* duty slew limit */
    int32_t step = c->slew_step;
    int32_t dy = uy - c->duty[0], dp = up - c->duty[1];
    if (sh_abs32(dy) > step) {
        uy = c->duty[0] + (dy > 0 ? step : -step);
        faults |= SH_F_RATE_LIMIT;
    }
    if (sh_abs32(dp) > step) {
        up = c->duty[1] + (dp > 0 ? step : -step);
        faults |= SH_F_RATE_LIMIT;
    }
    /* hard clamp: never drive further into a travel limit */
    if ((by > 0 && uy > 0) || (by < 0 && uy < 0)) uy = 0;
    if ((bp > 0 && up > 0) || (bp < 0 && up < 0)) up = 0;
    c->faults = faults;
    c->duty[0] = uy; c->duty[1] = up;
    out->duty[0] = (float)uy * (1.0f / SH_D_PER_DUTY);
    out->duty[1] = (float)up * (1.0f / SH_D_PER_DUTY);
    outputs(c);
}

/* ------------------------------------------------------------------ accessors */
uint8_t sh_core_mode(const sh_core_t *c) { return c->mode; }
uint32_t sh_core_faults(const sh_core_t *c) { return c->faults; }
uint64_t sh_core_time_us(const sh_core_t *c) { return c->time_us; }
void sh_core_rates(const sh_core_t *c, float out[6])
{
    for (int i = 0; i < 6; i++) out[i] = (float)c->rates[i] * SH_RAD_S_PER_W;
}
int sh_core_param_get(const sh_core_t *c, uint16_t id, float *value)
{
    int i = param_index(id);
    if (i < 0) return SH_UNKNOWN_PARAM;
    *value = c->p[i];
    return SH_OK;
}
uint32_t sh_core_rx_good(const sh_core_t *c) { return c->rx_good; }
uint32_t sh_core_rx_bad(const sh_core_t *c) { return c->rx_bad; }
int sh_core_calibrating(const sh_core_t *c) { return (c->faults & SH_F_GYRO_CALIBRATING) != 0u; }
size_t sh_core_sizeof(void) { return sizeof(sh_core_t); }
