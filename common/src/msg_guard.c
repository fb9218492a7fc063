#include "pendulum/msg_guard.h"

#include <stdint.h>

int msg_strings_fit(const void *buf, int len, int offset, int n, int tail)
{
    const uint8_t *b = buf;
    int64_t pos = offset;
    for (int i = 0; i < n; i++) {
        if (pos + 4 > len) {
            return 0;
        }
        /* LCM writes the length big-endian, including the NUL. */
        const int64_t slen = (int32_t)((uint32_t)b[pos] << 24 | (uint32_t)b[pos + 1] << 16 |
                                       (uint32_t)b[pos + 2] << 8 | (uint32_t)b[pos + 3]);
        pos += 4;
        if (slen < 1 || slen > len - pos) {
            return 0;
        }
        pos += slen;
    }
    return pos + tail <= len;
}

/* The numbers are the generated encoder's (tests/lcm/test_codec.cc compares): the fingerprint
 * 8, then the fields in the order of the .lcm file. */
const struct msg_layout msg_layouts[MSG_TYPE_COUNT] = {
    /* utime, seq, t_card, enc_cart, enc_pend, lockstep, flags, source_id, source_start, mac */
    [MSG_Q8_SAMPLE] = {"q8_sample_t", 8 + 8 + 8 + 8 + 4 + 4 + 1 + 4 + 8 + 8 + 32, 0, {0, 0}, 0},
    /* utime, seq, sample_seq, force, mode, enable, source_id, source_start, mac */
    [MSG_FORCE_CMD] = {"force_cmd_t", 8 + 8 + 8 + 8 + 8 + 1 + 1 + 8 + 8 + 32, 0, {0, 0}, 0},
    /* utime, seq, mode | mode_name, reason | fault_code, 4 + 1 + 4 + 1 + 4 + 5 + 3 doubles with
     * n_gain, khat, ..., mpc_case, input_weight, T_pred, horizon, period, 8 timing doubles,
     * 12 int64 counters, source_id, source_start, commander, other_source_id,
     * other_source_start, three int64 counters, 6 latency and age doubles, phase_locked,
     * card_period, phase_locks, dist_bias, dist_friction */
    [MSG_CTRL_STATUS] = {"ctrl_status_t", 8 + 8 + 8 + 1, 2, {15, 127},
                         4 + 8 + 32 + 8 + 32 + 8 + 32 + 1 + 40 + 8 + 8 + 8 + 1 + 8 + 8 + 2 + 8 +
                             64 + 96 + 8 + 8 + 1 + 8 + 8 + 24 + 48 + 1 + 8 + 8 + 8 + 8},
    /* utime, seq, statusword, controlword, state | state_name, fault_reason | op_mode,
     * torque_target, torque_actual, force_actual, error_code, four int64 counters, bus_state,
     * link_fault, emcy_code, four int64 (error frames, EMCYs, sample, recoveries), four int64
     * (commander, foreign, forged, replayed commands), phase, reset_required, last_reset, resets,
     * warning, warnings, nine int64 counters (intrusions .. operator_replayed), source_id,
     * source_start, mac */
    [MSG_DRIVE_STATUS] = {"drive_status_t", 8 + 8 + 8 + 2 + 2 + 1, 2, {31, 95},
                          1 + 2 + 2 + 8 + 2 + 32 + 1 + 1 + 2 + 32 + 32 + 1 + 1 + 1 + 8 + 1 + 8 +
                              72 + 8 + 8 + 32},
    /* utime, seq, t, x[4], force, force_cmd, energy, flags */
    [MSG_PLANT_TRUTH] = {"plant_truth_t", 8 + 8 + 8 + 8 + 32 + 8 + 8 + 8 + 4, 0, {0, 0}, 0},
    /* utime, seq, command, source_id, source_start, mac */
    [MSG_OPERATOR_CMD] = {"operator_cmd_t", 8 + 8 + 8 + 1 + 8 + 8 + 32, 0, {0, 0}, 0},
};

int msg_max_size(enum msg_type t)
{
    if ((unsigned)t >= MSG_TYPE_COUNT) {
        return 0;
    }
    const struct msg_layout *l = &msg_layouts[t];
    int n = l->head + l->tail;
    for (int i = 0; i < l->nstrings; i++) {
        n += 4 + l->string_max[i] + 1;
    }
    return n;
}

int msg_check(enum msg_type t, const void *buf, int len)
{
    if ((unsigned)t >= MSG_TYPE_COUNT || !buf || len < 0 || len > msg_max_size(t)) {
        return 0;
    }
    const struct msg_layout *l = &msg_layouts[t];
    const uint8_t *b = buf;
    int64_t pos = l->head;
    for (int i = 0; i < l->nstrings; i++) {
        if (pos + 4 > len) {
            return 0;
        }
        const int64_t slen = (int32_t)((uint32_t)b[pos] << 24 | (uint32_t)b[pos + 1] << 16 |
                                       (uint32_t)b[pos + 2] << 8 | (uint32_t)b[pos + 3]);
        pos += 4;
        if (slen < 1 || slen > l->string_max[i] + 1 || slen > len - pos) {
            return 0;
        }
        /* The decoder copies the bytes as they are: the NUL must be where the length says. */
        if (b[pos + slen - 1] != 0) {
            return 0;
        }
        pos += slen;
    }
    return pos + l->tail == len;
}
