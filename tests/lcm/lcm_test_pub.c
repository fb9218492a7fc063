/*
 * Publishes a known sequence of every pendulum message type over real LCM, for the Python
 * subscriber of test_lcm_exchange.py. Usage: pendulum-lcm-test-pub COUNT PERIOD_MS
 * The field values are functions of the index i, so the subscriber can check each one.
 */
#include <lcm/lcm.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "pendulum_ctrl_status_t.h"
#include "pendulum_drive_status_t.h"
#include "pendulum_force_cmd_t.h"
#include "pendulum_plant_truth_t.h"
#include "pendulum_q8_sample_t.h"

int main(int argc, char **argv)
{
    if (argc != 3) {
        fprintf(stderr, "usage: %s COUNT PERIOD_MS\n", argv[0]);
        return 2;
    }
    const int count = atoi(argv[1]);
    const int period_ms = atoi(argv[2]);
    /* NULL: liblcm takes $LCM_DEFAULT_URL, which the tests set. */
    const char *url = NULL;
    lcm_t *lcm = lcm_create(url);
    if (!lcm) {
        fprintf(stderr, "lcm_create(%s) failed\n", url ? url : "default");
        return 1;
    }
    for (int i = 0; i < count; i++) {
        pendulum_q8_sample_t q8 = {.utime = 1000 + i, .seq = i, .t_card = 0.001 * i,
                                   .enc_cart = 100 * i, .enc_pend = (1 << 24) - 1 - i,
                                   .lockstep = (int8_t)(i & 1), .flags = i % 8};
        pendulum_force_cmd_t fc = {.utime = 2000 + i, .seq = i, .sample_seq = i - 1,
                                   .force = -0.5 * i, .mode = 1, .enable = 1};
        pendulum_plant_truth_t tr = {.utime = 3000 + i, .seq = i, .t = 0.005 * i,
                                     .x = {0.01 * i, 3.14159, -0.1 * i, 0.2 * i},
                                     .force = 1.5 * i, .force_cmd = 1.25 * i, .energy = -3.2,
                                     .flags = 1};
        char mode_name[32], reason[64];
        snprintf(mode_name, sizeof mode_name, "SWINGUP");
        snprintf(reason, sizeof reason, "message %d", i);
        pendulum_ctrl_status_t cs;
        memset(&cs, 0, sizeof cs);
        cs.utime = 4000 + i;
        cs.seq = i;
        cs.mode = 1;
        cs.mode_name = mode_name;
        cs.reason = reason;
        cs.n_gain = 5;
        for (int k = 0; k < 5; k++) {
            cs.khat[k] = k + 0.5 * i;
        }
        cs.horizon = 30;
        cs.overruns = i;
        char state_name[] = "OPERATION_ENABLED";
        pendulum_drive_status_t ds;
        memset(&ds, 0, sizeof ds);
        ds.utime = 5000 + i;
        ds.seq = i;
        ds.statusword = 0x0237;
        ds.state = 4;
        ds.state_name = state_name;
        ds.fault_reason = "";
        ds.torque_actual = (int16_t)(-10 * i);
        ds.frames_rx = 7 * i;

        if (pendulum_q8_sample_t_publish(lcm, "PENDULUM_Q8", &q8) != 0 ||
            pendulum_force_cmd_t_publish(lcm, "PENDULUM_FORCE", &fc) != 0 ||
            pendulum_plant_truth_t_publish(lcm, "PENDULUM_TRUTH", &tr) != 0 ||
            pendulum_ctrl_status_t_publish(lcm, "PENDULUM_CTRL", &cs) != 0 ||
            pendulum_drive_status_t_publish(lcm, "PENDULUM_DRIVE", &ds) != 0) {
            fprintf(stderr, "publish failed at %d\n", i);
            lcm_destroy(lcm);
            return 1;
        }
        struct timespec ts = {.tv_sec = 0, .tv_nsec = period_ms * 1000000L};
        nanosleep(&ts, NULL);
    }
    lcm_destroy(lcm);
    return 0;
}
