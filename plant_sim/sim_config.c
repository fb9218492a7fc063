#include <math.h>
#include <stddef.h>
#include <stdlib.h>
#include <string.h>

#include "plant.h"
#include "pendulum/bus_config.h"
#include "pendulum/canopen_config.h"
#include "pendulum/model_config.h"
#include "pendulum/q8_config.h"

#define S struct sim_config

static const char *const mode_names[] = {"realtime", "lockstep", NULL};
static const char *const truth_names[] = {"sample", "step", "none", NULL};
static const char *const drive_names[] = {"lcm", "can", NULL};
static const char *const glitch_names[] = {"none", "stuck", "jump", NULL};
static const char *const channel_names[] = {"cart", "pend", "both", NULL};
static const char *const coulomb_names[] = {"stick", "smooth", NULL};
static const char *const pend_zero_names[] = {"hanging", "start", NULL};

/* One row per key: the file, --set, --help and --check-config all read this table. */
static const struct cfg_key keys[] = {
    BUS_CFG_LCM_URL(S),
    BUS_CFG_FOLLOW_KEYS(S),
    BUS_CFG_AUTH_KEY(S, "samples and force commands"),
    BUS_CFG_REPLAY_WINDOW(S),

    CFG_E(S, mode, "sim", "mode", "realtime", mode_names,
          "realtime: against the wall clock; lockstep: one control period per force command"),
    CFG_D(S, step, "sim", "step", "0.001", 1e-5, 0.01, "s", "RK4 integration step"),
    CFG_D(S, sample_period, "sim", "sample_period", "0.001", 1e-5, 1.0, "s",
          "Q8 sample period in real time (a multiple of the step)"),
    CFG_D(S, control_period, "sim", "control_period", "0.005", 1e-5, 1.0, "s",
          "Tc: time integrated per force command in lockstep (a multiple of the step)"),
    CFG_D(S, duration, "sim", "duration", "0", 0, 1e7, "s",
          "simulated time after which the simulator exits 0 (0: until stopped)"),
    CFG_D(S, x0[0], "sim", "x0_q1", "0", -10, 10, "m", "initial cart position"),
    CFG_D(S, x0[1], "sim", "x0_q2", "3.141592653589793", -100, 100, "rad",
          "initial rod angle (0 upright, pi hanging)"),
    CFG_D(S, x0[2], "sim", "x0_q1dot", "0", -10, 10, "m/s", "initial cart velocity"),
    CFG_D(S, x0[3], "sim", "x0_q2dot", "0", -100, 100, "rad/s", "initial rod angular velocity"),
    CFG_E(S, truth_every, "sim", "truth", "sample", truth_names,
          "PENDULUM_TRUTH every Q8 sample (lockstep: every control period), every step, or "
          "none (the summary's judge figures still come from the true state, at the samples)"),
    CFG_I(S, rt_priority, "sim", "rt_priority", "0", 0, 99, "",
          "SCHED_FIFO priority of the loop in real time (0: normal scheduling)"),
    CFG_I(S, seed, "sim", "seed", "1", 0, 2147483647, "",
          "seed of every random scenario (noise, loss, jitter)"),

    MODEL_CFG_KEYS(S, plant, "plant"),
    CFG_E(S, coulomb, "plant", "coulomb", "stick", coulomb_names,
          "stick: true stick-slip (held at rest while |holding force| <= fc); smooth: the "
          "controller model's fc tanh(q1dot / fc_vel)"),
    CFG_D(S, bias, "plant", "bias", "0", -100, 100, "N",
          "a constant force on the cart beside the drive's, positive to the right (a cable, a "
          "slope, an amplifier offset); the controller is not told"),

    CFG_D(S, track_half, "track", "half_length", "0.5", 0.01, 10, "m",
          "half-length of the usable track"),
    CFG_D(S, track_margin, "track", "margin", "0.05", 0, 1, "m",
          "usable track end to the hard end stop"),

    Q8_CFG_ENCODER_KEYS(S, q8, "q8"),
    CFG_D(S, enc_phase, "q8", "enc_phase", "0.5", 0, 0.999999, "counts",
          "fraction of a count at which the power-on position sits (floor quantisation)"),
    CFG_E(S, pend_zero, "q8", "pend_zero", "hanging", pend_zero_names,
          "pendulum counter zero: hanging (powered on hanging, then moved to sim.x0_q2) or "
          "start (powered on at sim.x0_q2, wherever that is)"),
    Q8_CFG_OUTPUT_KEYS(S, q8, "q8"),

    CFG_E(S, drive, "drive", "source", "lcm", drive_names,
          "where the force comes from: lcm (PENDULUM_FORCE, as the Q8 analog output) or can"),
    CFG_D(S, force_timeout, "drive", "force_timeout", "0.05", 0.001, 10, "s",
          "real time: a command is held at most this long, then zero force"),
    CFG_S(S, can_interface, "can", "interface", "vcan0",
          "drive.source = can: the SocketCAN interface of the emulated drive"),
    CFG_I(S, can.node, "can", "node", NULL, 1, 127, "", "the emulated drive's node id"),
    CFG_I(S, can.hb_ms, "can", "heartbeat_ms", NULL, 0, 60000, "ms",
          "heartbeat period at power-on (0x1017; the bridge writes its own)"),
    CFG_I(S, can.watchdog_ms, "can", "watchdog_ms", NULL, 0, 60000, "ms",
          "RPDO timeout at power-on (0x2003; the bridge writes its own): quick stop, EMCY"),
    CFG_D(S, can.current_lag, "can", "current_lag", NULL, 0, 1, "s",
          "time constant of the drive's current loop (first order; 0: none)"),
    CO_SCALE_CFG_KEYS(S, can.scale, "can", "torque limit at power-on (0x6072)"),

    CFG_D(S, lockstep_republish, "lockstep", "republish", "0.1", 0.001, 10, "s",
          "re-send the awaited sample after this long without an answer (wall clock)"),
    CFG_D(S, lockstep_give_up, "lockstep", "give_up", "0", 0, 1e6, "s",
          "exit 1 after this long without an answer (0: wait forever)"),

    CFG_D(S, noise_cart, "noise", "cart_std", "0", 0, 0.1, "m",
          "cart position noise before quantisation, 1 sigma"),
    CFG_D(S, noise_pend, "noise", "pend_std", "0", 0, 1, "rad",
          "rod angle noise before quantisation, 1 sigma"),

    CFG_E(S, glitch_mode, "glitch", "mode", "none", glitch_names,
          "encoder glitch: none, stuck (counter frozen) or jump (counter offset)"),
    CFG_E(S, glitch_channel, "glitch", "channel", "pend", channel_names,
          "encoder the glitch hits"),
    CFG_D(S, glitch_start, "glitch", "start", "1", 0, 1e7, "s", "glitch start"),
    CFG_D(S, glitch_duration, "glitch", "duration", "0.1", 0, 1e7, "s", "glitch length"),
    CFG_I(S, glitch_jump, "glitch", "jump_counts", "100", -8388608, 8388607, "counts",
          "counts added to the counter while a jump glitch lasts"),

    CFG_D(S, loss_percent, "loss", "percent", "0", 0, 100, "%", "samples dropped at random"),
    CFG_D(S, loss_burst_start, "loss", "burst_start", "0", 0, 1e7, "s", "burst start"),
    CFG_D(S, loss_burst_duration, "loss", "burst_duration", "0", 0, 1e7, "s",
          "every sample latched in the burst is dropped (0: no burst)"),

    CFG_D(S, delay_mean, "delay", "mean", "0", 0, 0.5, "s",
          "latch-to-publish delay (lockstep: the sample shows the encoders this long ago)"),
    CFG_D(S, delay_jitter, "delay", "jitter", "0", 0, 0.5, "s",
          "uniform +- spread of the delay (at most the mean)"),
    CFG_B(S, delay_reorder, "delay", "reorder", "false",
          "real time: jittered samples may overtake each other (a network); false: they keep "
          "their order (a serial link), which lengthens some delays"),

    CFG_D(S, push_time, "push", "time", "1", 0, 1e7, "s", "start of the push"),
    CFG_D(S, push_force, "push", "force", "0", -10000, 10000, "N",
          "external force on the cart, beside the amplifier's (0: no push)"),
    CFG_D(S, push_duration, "push", "duration", "0.01", 0, 100, "s", "length of the push"),

    CFG_D(S, change_time, "change", "time", "1", 0, 1e7, "s", "time of the parameter change"),
    CFG_D(S, change_m0_add, "change", "m0_add", "0", 0, 1000, "kg", "mass added to the cart"),
    CFG_D(S, change_tip_mass, "change", "tip_mass", "0", 0, 100, "kg",
          "point mass added on the rod"),
    CFG_D(S, change_tip_distance, "change", "tip_distance", "0.902", 0, 10, "m",
          "distance of that mass from the pivot"),

    /* What a run is judged by (the summary's "judge"), as tools/lib/pendulum_hil.py's
     * figures() takes them from the recorded truth. */
    CFG_D(S, judge.last, "judge", "last", "5", 0.001, 3600, "s",
          "the balance figures (rms angle, cart and force, max angle) are over the run's last "
          "this long"),
    CFG_D(S, judge.up_band, "judge", "up_band", "0.1", 0.001, 3.14159, "rad",
          "the rod is up within this of upright (swing-up time, up time)"),
    CFG_D(S, judge.end_band, "judge", "end_band", "0.2", 0.001, 3.14159, "rad",
          "upright at the end: the rod within this of upright over the whole of judge.last"),
};

const struct cfg_key *sim_config_keys(size_t *n)
{
    *n = sizeof keys / sizeof keys[0];
    return keys;
}

int sim_config_init(struct cfg *c, struct sim_config *s, struct cfg_error *e)
{
    size_t n;
    /* The [plant], [q8] and [can] rows take the libraries' defaults (the paper's Table 2, the
     * rig's card and drive). */
    model_params_default(&s->plant);
    q8_config_default(&s->q8);
    dcan_config_default(&s->can);
    const struct cfg_key *k = sim_config_keys(&n);
    return cfg_init(c, k, n, s, e);
}

double sim_config_truth_interval(const struct sim_config *s)
{
    if (s->truth_every == SIM_TRUTH_STEP) {
        return s->step;
    }
    return s->mode == SIM_LOCKSTEP ? s->control_period : s->sample_period;
}

static int multiple_of(double a, double step)
{
    const double r = a / step;
    return fabs(r - nearbyint(r)) < 1e-6 && nearbyint(r) >= 1.0;
}

int sim_config_check(const struct cfg *c, const struct sim_config *s, struct cfg_error *e)
{
    const char *key = NULL;
    const char *why = model_params_check_key(&s->plant, &key);
    if (why) {
        return cfg_fail(c, "plant", key, e, "%s", why);
    }
    if (q8_config_check_cfg(c, &s->q8, e) != 0) {
        return -1;
    }
    /* lcm_create's own checks, made without creating anything. */
    if (cfg_lcm_url_fail(c, s->lcm_url, e) != 0) {
        return -1;
    }
    if (!multiple_of(s->sample_period, s->step)) {
        return cfg_fail(c, "sim", "sample_period", e, "%g s is not a multiple of the step %g s",
                        s->sample_period, s->step);
    }
    if (!multiple_of(s->control_period, s->step)) {
        return cfg_fail(c, "sim", "control_period", e, "%g s is not a multiple of the step %g s",
                        s->control_period, s->step);
    }
    /* The smoothed Coulomb term is a stiff spring in velocity: RK4 needs its rate well inside
     * the stability region. */
    const double rate = s->plant.fc / (s->plant.fc_vel * s->plant.m0);
    if (s->coulomb == SIM_COULOMB_SMOOTH && rate * s->step > 1.0) {
        return cfg_fail(c, "plant", "fc_vel", e,
                        "%g m/s with fc = %g N is too stiff for the step %g s (need fc / (fc_vel "
                        "m0) * step <= 1)",
                        s->plant.fc_vel, s->plant.fc, s->step);
    }
    const size_t window = judge_window(&s->judge, sim_config_truth_interval(s));
    if (window > JUDGE_WINDOW_MAX) {
        return cfg_fail(c, "judge", "last", e,
                        "%g s is %zu samples of the true state at one per %g s; at most %d",
                        s->judge.last, window, sim_config_truth_interval(s), JUDGE_WINDOW_MAX);
    }
    const double stop = s->track_half + s->track_margin;
    if (fabs(s->x0[0]) >= stop) {
        return cfg_fail(c, "sim", "x0_q1", e, "%g m is beyond the end stops at +-%g m", s->x0[0],
                        stop);
    }
    if (s->delay_jitter > s->delay_mean) {
        return cfg_fail(c, "delay", "jitter", e, "%g s is more than the mean delay %g s",
                        s->delay_jitter, s->delay_mean);
    }
    if (s->change_tip_mass > 0.0 && !(s->change_tip_distance > 0.0)) {
        return cfg_fail(c, "change", "tip_distance", e, "must be positive with a tip mass");
    }
    const double amp_at_dac_max = s->q8.dac_volts_max * s->q8.amp_newton_per_volt;
    if (amp_at_dac_max < 40.0 || s->q8.amp_force_max < 40.0) {
        /* Not an error of the plant, but the controller's 40 N would be clipped: say so. */
        fprintf(stderr, "pendulum-sim: warning: the force path tops out at %g N, below the "
                        "controller's 40 N\n",
                fmin(amp_at_dac_max, s->q8.amp_force_max));
    }
    return 0;
}
