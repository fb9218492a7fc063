#include "settings.h"

#include "pendulum/bus_config.h"
#include "pendulum/model_config.h"
#include "pendulum/q8_config.h"
#include "pendulum/os.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef struct daemon_settings S;

static const char *const rt_names[] = {"off", "preferred", "required", NULL};
static const char *const solver_names[] = {"dense", "structured", NULL};
static const char *const est_names[] = {"kalman", "differentiator", NULL};
/* enum sup_homing's order. */
static const char *const homing_names[] = {"off", "left", "right", "offset", NULL};

/* Defaults are the paper's (Table 2, Tc 5 ms, T 40 ms, N 30) where it gives them; NULL
 * defaults keep the library's own (the swing-up gains live with the reference). */
static const struct cfg_key keys[] = {
    CFG_D(S, period, "loop", "period", "0.005", 0.001, 0.05, "s", "control period Tc"),
    CFG_I(S, priority, "loop", "priority", "50", 0, 1000, "", "SCHED_FIFO priority (clamped to 1..99)"),
    CFG_E(S, realtime, "loop", "realtime", "preferred", rt_names,
          "real-time scheduling and locked memory: off, preferred (warn if refused), required"),
    CFG_I(S, cpu, "loop", "cpu", "-1", -1, 1023, "", "CPU to pin the loop to (-1: none)"),
    CFG_B(S, lock_memory, "loop", "lock_memory", "true", "mlockall and prefault before the loop"),
    CFG_B(S, lockstep, "loop", "lockstep", "false",
          "tick on each Q8 sample instead of the clock (with pendulum-sim --lockstep)"),
    CFG_B(S, phase_lock, "loop", "phase_lock", "true",
          "real time: wake up in phase with the card's samples (false: a free-running grid)"),
    /* Past most of the arrivals' jitter, so that the sample is there (a late one is waited
     * for, up to half a card period), and well inside the card's period (1 ms), so that it is
     * the one just latched; taken modulo the card's period. */
    CFG_D(S, phase_offset, "loop", "phase_offset", "0.0001", 0, 0.005, "s",
          "wake-up this long after a sample's expected arrival (with phase_lock)"),
    /* 0: an idle CPU polls instead of halting. On this 2-core VM (tools/bench-latency, -1 and
     * 0 side by side): the loop's compute 66-85 -> 33-43 us mean, sample-to-force p99
     * 347-3181 -> 219-253 us. */
    CFG_I(S, cpu_latency, "loop", "cpu_latency", "0", -1, 100000, "us",
          "real time: the CPUs' wake-up latency the daemon asks the kernel for while it runs "
          "(PM QoS, /dev/cpu_dma_latency, needs root); -1: the system's own"),
    /* Off: on this 2-core host the hand-over saved about 4 us of the loop's compute and cost
     * p99 sample-to-force 0.4 ms -> 1.7-2.3 ms (tools/bench-latency, side by side). */
    CFG_B(S, publish_thread, "loop", "publish_thread", "false",
          "real time: PENDULUM_FORCE sent by a thread of its own at the loop's priority "
          "(false: by the loop)"),

    CFG_I(S, mpc_case, "mpc", "case", "3", 1, 4, "", "closed-form case of the paper, 1..4"),
    CFG_E(S, solver, "mpc", "solver", "structured", solver_names, "gain solver"),
    CFG_D(S, lambda, "mpc", "lambda", "0.1", 0, 1e6, "", "input weight (cases 3 and 4)"),
    CFG_D(S, T, "mpc", "T", "0.04", 0.001, 1, "s", "prediction step, a multiple of the period"),
    CFG_I(S, horizon, "mpc", "horizon", "30", 2, MPC_HORIZON_MAX, "steps", "prediction horizon N"),
    CFG_D(S, weights[0], "mpc", "weight_q1", "1", 0, 1e6, "", "state weight of the cart position"),
    CFG_D(S, weights[1], "mpc", "weight_q2", "1", 0, 1e6, "", "state weight of the rod angle"),
    CFG_D(S, weights[2], "mpc", "weight_q1dot", "1", 0, 1e6, "", "state weight of the cart velocity"),
    CFG_D(S, weights[3], "mpc", "weight_q2dot", "1", 0, 1e6, "", "state weight of the rod rate"),
    CFG_D(S, weights[4], "mpc", "weight_integral", "1", 0, 1e6, "",
          "state weight of the cart-position integral (case 4)"),
    CFG_D(S, friction_speed, "mpc", "friction_speed", NULL, 1e-5, 1, "m/s",
          "the cart friction's feedforward turns its sign over this speed (tanh of the speed a "
          "prediction step ahead)"),

    CFG_D(S, force_max, "limits", "force_max", "40", 0.1, 1000, "N", "force limit"),
    CFG_D(S, force_hold, "limits", "force_hold", "0.05", 0, 10, "s",
          "how long the drive holds a command when no new one comes (the simulator's "
          "drive.force_timeout); across a stall the estimate assumes zero force after it"),
    CFG_D(S, track_half, "limits", "track_half", "0.5", 0.05, 10, "m",
          "half-length of the track the swing-up reference must stay inside"),
    CFG_D(S, track_limit, "limits", "track_limit", "0.47", 0.05, 10, "m",
          "|q1| beyond which the supervisor cuts the force"),

    CFG_D(S, stale_timeout, "supervisor", "stale_timeout", "0.009", 0.002, 10, "s",
          "no fresh Q8 sample for this long: zero force, wait for the plant"),
    CFG_D(S, resume_window, "supervisor", "resume_window", "0.1", 0, 10, "s",
          "samples back within this long after a gap: control carries on along the reference"),
    CFG_D(S, start_delay, "supervisor", "start_delay", "0.05", 0, 10, "s",
          "samples this long before motion starts, from wherever the rod is (the estimate's rates "
          "settle)"),
    CFG_D(S, settle_time, "supervisor", "settle_time", "0.5", 0, 60, "s",
          "a cause of SAFE gone this long before a recovery (a catch or a swing-up from where "
          "the rod is)"),
    CFG_D(S, fall_angle, "supervisor", "fall_angle", "0.6", 0.05, 3.1, "rad",
          "|rod angle| beyond this while balancing: fallen, swing up again"),
    CFG_D(S, track_error_max, "supervisor", "track_error_max", "1.0", 0.05, 6.3, "rad",
          "rod angle error beyond this during swing-up: new reference from where it is"),
    CFG_I(S, max_retries, "supervisor", "max_retries", "5", 0, 1000000, "",
          "automatic recoveries from SAFE before FAULT (an operator FAULT_RESET clears it)"),
    CFG_D(S, recentre_force, "supervisor", "recentre_force", "6", 0, 40, "N",
          "force limit of SAFE's slow re-centring of a cart left near a track end (0: none)"),
    CFG_D(S, max_rate, "supervisor", "max_rate", "60", 1, 1000, "rad/s",
          "a rod rate beyond this is impossible: bad state"),
    CFG_D(S, drive_timeout, "supervisor", "drive_timeout", "0", 0, 10, "s",
          "no drive status (PENDULUM_DRIVE) for this long: SAFE (0: no drive configured)"),
    CFG_D(S, plan_lead, "supervisor", "plan_lead", "0.01", 0.001, 1, "s",
          "a swing-up is planned for the state this far ahead and starts then; a late plan is "
          "asked for again with twice the lead (a multiple of the period)"),
    CFG_D(S, plan_timeout, "supervisor", "plan_timeout", "0.5", 0.002, 10, "s",
          "no usable swing-up plan this long after it was asked for: SAFE"),
    CFG_B(S, arm_at_start, "supervisor", "arm_at_start", "true",
          "armed from the start; false: no motion until an operator ARM (tools/ctl arm)"),

    /* Off by default: the card's zero is the cart's place at power-on, and the simulator, the
     * demo and the tests power on with the cart centred (as the paper's rig is started); a rig
     * whose cart may stand anywhere at power-on sets left or right. */
    CFG_E(S, homing_mode, "homing", "mode", "off", homing_names,
          "power-on homing before the first swing-up: off (powered on centred), left or right "
          "(a slow move to that end stop, found by the cart stalling), offset (the cart stood at "
          "homing.offset at power-on)"),
    CFG_D(S, homing_stop, "homing", "stop", "0.55", 0.05, 10, "m",
          "track centre to each end stop (left and right)"),
    CFG_D(S, homing_offset, "homing", "offset", "0", -10, 10, "m",
          "mode offset: where the cart stood at power-on"),
    CFG_D(S, homing_force, "homing", "force", "10", 0.1, 1000, "N",
          "force limit of the homing move"),
    CFG_D(S, homing_speed, "homing", "speed", "0.2", 0.01, 2, "m/s",
          "speed of the homing move (twice this cuts it)"),
    CFG_D(S, homing_timeout, "homing", "timeout", "10", 0.1, 600, "s",
          "no end stop (or not back at the centre) this long: SAFE"),

    CFG_D(S, status_rate, "status", "rate", "10", 0.1, 200, "Hz", "PENDULUM_CTRL publication rate"),
    CFG_I(S, status_priority, "status", "priority", "0", 0, 98, "",
          "SCHED_FIFO priority of the status side, below loop.priority (it reads PENDULUM_DRIVE "
          "for the loop's drive check: a rig with a drive sets it); 0: normal scheduling"),
    BUS_CFG_LCM_URL(S),
    CFG_D(S, commander_timeout, "bus", "commander_timeout", "0.5", 0.01, 60, "s",
          "another controller on PENDULUM_FORCE unheard this long is gone; while it is heard "
          "and started earlier, this one does not command (SAFE, FAULT_COMMANDER)"),
    BUS_CFG_AUTH_KEY(S, "samples, force commands, the drive's status and operator commands"),
    BUS_CFG_REPLAY_WINDOW(S),

    MODEL_CFG_KEYS(S, model, "model"),

    CFG_D(S, ref.n_accel, "reference", "n_accel", NULL, 0.05, 10, "g",
          "pivot acceleration limit of the energy control, multiples of g"),
    CFG_D(S, ref.k_energy, "reference", "k_energy", NULL, 0, 1e6, "(m/s^2)/J",
          "energy gain k (eq. 38)"),
    CFG_D(S, ref.k_center_p, "reference", "k_center_p", NULL, 0, 1e4, "1/s^2",
          "cart centring, position gain"),
    CFG_D(S, ref.k_center_d, "reference", "k_center_d", NULL, 0, 1e4, "1/s",
          "cart centring, velocity gain"),
    /* A swing-up reference is planned off the loop (up to 24 attempts, control/src/reference.c;
     * every one of 30 s timing out took 0.06 s, pendulum-mpc reference --t_max 30 --k_energy
     * 0.01): 30 s keeps the worst case well inside supervisor.plan_timeout. */
    CFG_D(S, ref.t_max, "reference", "t_max", NULL, 0.1, 30, "s",
          "longest swing-up reference"),

    CFG_E(S, est_kind, "estimator", "kind", "kalman", est_names,
          "state estimator: extended Kalman filter or filtered differentiator"),
    CFG_D(S, est.accel_std_q1, "estimator", "accel_std_q1", NULL, 1e-6, 1e3, "m/s^2",
          "Kalman process noise: unmodelled cart acceleration"),
    CFG_D(S, est.accel_std_q2, "estimator", "accel_std_q2", NULL, 1e-6, 1e3, "rad/s^2",
          "Kalman process noise: unmodelled rod acceleration"),
    CFG_D(S, est.force_std, "estimator", "force_std", NULL, 0, 1e3, "N",
          "Kalman process noise: unknown force on the cart (acts on both axes)"),
    CFG_B(S, est.disturbance, "estimator", "disturbance", "true",
          "estimate what the model does not know about the cart, a bias force and the level of "
          "its Coulomb friction (model.fc is where that starts), and feed both forward (kalman "
          "only); false: no bias, friction model.fc"),
    CFG_D(S, est.bias_std, "estimator", "bias_std", NULL, 0, 100, "N/sqrt(s)",
          "how fast the bias force may drift (random walk)"),
    CFG_D(S, est.friction_std, "estimator", "friction_std", NULL, 0, 100, "N/sqrt(s)",
          "how fast the Coulomb friction level may drift (random walk)"),
    CFG_D(S, est.bias_max, "estimator", "bias_max", NULL, 0, 1000, "N",
          "the bias force's estimate is held within +-this"),
    CFG_D(S, est.friction_max, "estimator", "friction_max", NULL, 0, 100, "N",
          "the friction level's estimate is held within 0..this (at least model.fc)"),
    CFG_D(S, est.stick_speed, "estimator", "stick_speed", NULL, 0, 1, "m/s",
          "anti-windup: below this cart speed (plus two standard deviations of its estimate) "
          "the cart may be stuck: the friction level is not learned, nor the bias once the "
          "friction level is 0.5 N or more"),
    CFG_D(S, est.meas_std_q1, "estimator", "cart_std", NULL, 1e-9, 0.1, "m",
          "cart position noise (at least; more is learned from the samples)"),
    CFG_D(S, est.meas_std_q2, "estimator", "pend_std", NULL, 1e-6, 1, "rad",
          "rod angle noise (at least; more is learned from the samples)"),

    Q8_CFG_ENCODER_KEYS(S, q8, "q8"),
};

static const size_t n_keys = sizeof keys / sizeof keys[0];

/* The setting behind a reason of ctl_config_check, which names its own fields first: a
 * configuration error names the key a user would change. */
static void ctl_reason_key(const char *why, const char **section, const char **key)
{
    static const struct {
        const char *field, *section, *key;
    } map[] = {
        {"mpc_case", "mpc", "case"},           {"solver", "mpc", "solver"},
        {"lambda", "mpc", "lambda"},           {"Tc", "loop", "period"},
        {"T ", "mpc", "T"},                    {"N ", "mpc", "horizon"},
        {"state weights", "mpc", "weight_q1"}, {"force_max", "limits", "force_max"},
        {"ref_seconds_max", "reference", "t_max"}, {"ref.Tc", "loop", "period"},
        {"ref.t_max", "reference", "t_max"},   {"ref.force_max", "limits", "force_max"},
        {"the reference's force limit", "limits", "force_max"},
        {"friction_speed", "mpc", "friction_speed"},
    };
    *section = "mpc";
    *key = "case";
    for (size_t i = 0; i < sizeof map / sizeof map[0]; i++) {
        if (strncmp(why, map[i].field, strlen(map[i].field)) == 0) {
            *section = map[i].section;
            *key = map[i].key;
            return;
        }
    }
}

const struct cfg_key *settings_table(size_t *n)
{
    *n = n_keys;
    return keys;
}

void settings_defaults(struct daemon_settings *s)
{
    memset(s, 0, sizeof *s);
    /* The library defaults first, for every field the table does not name. */
    model_params_default(&s->model);
    ref_config_default(&s->ref);
    q8_config_default(&s->q8);
    est_config_default(&s->est, &s->q8);
    struct ctl_config cc;
    ctl_config_default(&cc);
    s->friction_speed = cc.friction_speed;
}

/* The [reference] key, or the key of another section, that a ref_config member comes from. */
static int fail_ref(const struct cfg *c, const char *field, struct cfg_error *e, const char *why)
{
    static const char *const from[][3] = {
        {"Tc", "loop", "period"},
        {"track_half", "limits", "track_half"},
        {"force_max", "limits", "force_max"},
        {"force_ref_max", "limits", "force_max"},
    };
    for (size_t i = 0; i < sizeof from / sizeof from[0]; i++) {
        if (!strcmp(field, from[i][0])) {
            return cfg_fail(c, from[i][1], from[i][2], e, "%s", why);
        }
    }
    for (size_t i = 0; i < n_keys; i++) {
        if (!strcmp(keys[i].section, "reference") && !strcmp(keys[i].key, field)) {
            return cfg_fail(c, "reference", field, e, "%s", why);
        }
    }
    /* A member no key sets (the truncation set): the library's default is wrong. */
    return cfg_fail(c, "reference", "t_max", e, "%s (reference.%s)", why, field);
}

/*
 * What the start checks later (the reference at the first swing-up, the estimator and the card
 * in loop_init, the URL in lcm_create), checked here so that --check-config refuses whatever
 * the start would refuse.
 */
static int settings_check_start(struct daemon_settings *s, const struct cfg *c,
                                struct cfg_error *e)
{
    const char *field = NULL;
    const char *why = ref_config_check(&s->ref, &field);
    if (why) {
        return fail_ref(c, field, e, why);
    }
    struct est est;
    why = est_init(&est, &s->est, &s->model);
    if (why) {
        /* The one check across keys names the limit a user would raise. */
        if (strstr(why, "friction limit")) {
            const int model = cfg_is_set(c, "model", "fc") && !cfg_is_set(c, "estimator",
                                                                          "friction_max");
            return cfg_fail(c, model ? "model" : "estimator", model ? "fc" : "friction_max", e,
                            "%s (%g N against %g N)", why, s->model.fc, s->est.friction_max);
        }
        return cfg_fail(c, "estimator", "kind", e, "%s", why);
    }
    if (q8_config_check_cfg(c, &s->q8, e) != 0) {
        return -1;
    }
    /* The status side must never preempt the loop (at the priority the loop will get). */
    const int loop_prio = os_fifo_priority(s->priority);
    if (s->status_priority > 0 && s->status_priority >= loop_prio) {
        return cfg_fail(c, "status", "priority", e, "%d is not below loop.priority (%d)",
                        s->status_priority, loop_prio);
    }
    if (cfg_lcm_url_fail(c, s->lcm_url, e) != 0) {
        return -1;
    }
    /* Read at start, before privileges are dropped or the credential directory goes. */
    return bus_cfg_key_fail(c, s->key_file, &s->key, e);
}

/* The homing move must be able to find the stop and come back: checked only for the modes that
 * use each key. */
static int settings_check_homing(const struct daemon_settings *s, const struct cfg *c,
                                 struct cfg_error *e)
{
    const int seek = s->homing_mode == SUP_HOMING_LEFT || s->homing_mode == SUP_HOMING_RIGHT;
    if (s->homing_mode == SUP_HOMING_OFF) {
        return 0;
    }
    if (seek && !(s->homing_stop > s->track_limit)) {
        return cfg_fail(c, "homing", "stop", e,
                        "%g m is inside limits.track_limit (%g m): the end stops lie beyond it",
                        s->homing_stop, s->track_limit);
    }
    if (s->homing_mode == SUP_HOMING_OFFSET && !(fabs(s->homing_offset) < s->track_limit)) {
        return cfg_fail(c, "homing", "offset", e,
                        "%g m is beyond limits.track_limit (%g m)", s->homing_offset,
                        s->track_limit);
    }
    if (!(s->homing_force <= s->force_max)) {
        return cfg_fail(c, "homing", "force", e, "%g N is above limits.force_max (%g N)",
                        s->homing_force, s->force_max);
    }
    if (!(s->homing_force > s->model.fc)) {
        return cfg_fail(c, "homing", "force", e,
                        "%g N does not overcome the cart's Coulomb friction model.fc (%g N)",
                        s->homing_force, s->model.fc);
    }
    if (seek && !(s->homing_speed * s->homing_timeout > 2.0 * s->homing_stop)) {
        return cfg_fail(c, "homing", "timeout", e,
                        "%g s at homing.speed %g m/s is shorter than the track (2 x homing.stop "
                        "= %g m)", s->homing_timeout, s->homing_speed, 2.0 * s->homing_stop);
    }
    return 0;
}

int settings_load(struct daemon_settings *s, struct cfg *c, const char *config_path,
                  char *const *sets, int nsets, struct cfg_error *e)
{
    settings_defaults(s);
    if (cfg_init(c, keys, n_keys, s, e) != 0) {
        return -1;
    }
    if (config_path && cfg_load_file(c, config_path, e) != 0) {
        return -1;
    }
    for (int i = 0; i < nsets; i++) {
        if (cfg_set(c, sets[i], e) != 0) {
            return -1;
        }
    }

    /* Checks across keys, reported against the key a user would change. */
    const double ratio = s->T / s->period;
    if (fabs(ratio - round(ratio)) > 1e-9 * ratio) {
        return cfg_fail(c, "mpc", "T", e, "%g s is not a multiple of the period %g s", s->T,
                        s->period);
    }
    if (s->track_limit > s->track_half + 0.2) {
        return cfg_fail(c, "limits", "track_limit", e, "%g m is far outside the track (%g m)",
                        s->track_limit, s->track_half);
    }
    /* Unless set, the plan lead is the default's 10 ms on the grid of the period in use. */
    if (!cfg_is_set(c, "supervisor", "plan_lead")) {
        s->plan_lead = fmax(1.0, round(s->plan_lead / s->period)) * s->period;
    }
    const double lead = s->plan_lead / s->period;
    if (lead < 1.0 - 1e-9 || fabs(lead - round(lead)) > 1e-9 * lead) {
        return cfg_fail(c, "supervisor", "plan_lead", e,
                        "%g s is not a multiple (1 or more) of the period %g s", s->plan_lead,
                        s->period);
    }
    if (!(s->plan_timeout > s->plan_lead)) {
        return cfg_fail(c, "supervisor", "plan_timeout", e,
                        "%g s must be longer than supervisor.plan_lead (%g s)", s->plan_timeout,
                        s->plan_lead);
    }
    const char *key = NULL;
    const char *why = model_params_check_key(&s->model, &key);
    if (why) {
        return cfg_fail(c, "model", key, e, "%s", why);
    }
    if (settings_check_homing(s, c, e) != 0) {
        return -1;
    }
    if (q8_config_check_cfg(c, &s->q8, e) != 0) {
        return -1;
    }
    s->ref.Tc = s->period;
    s->ref.track_half = s->track_half;
    s->ref.force_max = s->force_max;
    /* The reference keeps a quarter of the force for the feedback around it (30 of 40 N). */
    s->ref.force_ref_max = 0.75 * s->force_max;
    for (int i = 0; i < 5; i++) {
        if (!(s->weights[i] > 0.0)) {
            static const char *const names[] = {"weight_q1", "weight_q2", "weight_q1dot",
                                                "weight_q2dot", "weight_integral"};
            return cfg_fail(c, "mpc", names[i], e, "state weights must be positive");
        }
    }
    s->est.Tc = s->period;
    s->est.kind = (enum est_kind)s->est_kind;
    /* The filter's measurement noise is one count of the encoders as configured. */
    est_config_quantisation(&s->est, &s->q8);
    if (settings_check_start(s, c, e) != 0) {
        return -1;
    }
    struct ctl_config cc;
    settings_ctl_config(s, &cc);
    why = ctl_config_check(&cc);
    if (why) {
        const char *section;
        ctl_reason_key(why, &section, &key);
        return cfg_fail(c, section, key, e, "%s", why);
    }
    return 0;
}

void settings_ctl_config(const struct daemon_settings *s, struct ctl_config *cc)
{
    ctl_config_default(cc);
    cc->mpc_case = (enum mpc_case)s->mpc_case;
    cc->solver = (enum mpc_solver_kind)s->solver;
    cc->lambda = s->lambda;
    cc->T = s->T;
    cc->N = s->horizon;
    cc->Tc = s->period;
    for (int i = 0; i < MPC_NX_MAX; i++) {
        cc->weights[i] = s->weights[i];
    }
    cc->force_max = s->force_max;
    cc->friction_speed = s->friction_speed;
    cc->ref = s->ref;
    if (cc->ref_seconds_max < s->ref.t_max + 1.0) {
        cc->ref_seconds_max = s->ref.t_max + 1.0;
    }
}

int64_t settings_status_every(const struct daemon_settings *s)
{
    const int64_t n = (int64_t)(1.0 / (s->status_rate * s->period) + 0.5);
    return n > 0 ? n : 1;
}

void settings_sup_config(const struct daemon_settings *s, struct sup_config *sc)
{
    memset(sc, 0, sizeof *sc);
    sc->period = s->period;
    sc->stale_timeout = s->stale_timeout;
    sc->resume_window = s->resume_window;
    sc->start_delay = s->start_delay;
    sc->settle_time = s->settle_time;
    sc->omega = sqrt(s->model.m1 * s->model.ls * s->model.g / model_pivot_inertia(&s->model));
    sc->fall_angle = s->fall_angle;
    sc->track_error_max = s->track_error_max;
    sc->max_retries = s->max_retries;
    sc->recentre_force = s->recentre_force;
    sc->max_rate = s->max_rate;
    sc->track_limit = s->track_limit;
    sc->stop_accel = s->ref.n_accel * s->model.g;
    sc->drive_timeout = s->drive_timeout;
    sc->plan_lead = s->plan_lead;
    sc->plan_timeout = s->plan_timeout;
    sc->arm_at_start = s->arm_at_start;
    sc->homing = (enum sup_homing)s->homing_mode;
    sc->homing_stop = s->homing_stop;
    sc->homing_offset = s->homing_offset;
    sc->homing_force = s->homing_force;
    sc->homing_speed = s->homing_speed;
    sc->homing_timeout = s->homing_timeout;
    sc->cart_fr = s->model.fr;
    sc->cart_fc = s->model.fc;
}

void settings_print_help(FILE *f)
{
    struct daemon_settings s;
    struct cfg c;
    struct cfg_error e;
    settings_defaults(&s);
    if (cfg_init(&c, keys, n_keys, &s, &e) == 0) {
        cfg_print_help(f, &c);
    }
}
