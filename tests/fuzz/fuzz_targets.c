#include "fuzz_targets.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "pendulum/config.h"
#include "pendulum/msg_guard.h"
#include "pendulum_ctrl_status_t.h"
#include "pendulum_drive_status_t.h"
#include "pendulum_force_cmd_t.h"
#include "pendulum_operator_cmd_t.h"
#include "pendulum_plant_truth_t.h"
#include "pendulum_q8_sample_t.h"
#include "plant.h"
#include "settings.h"

#define FUZZ_ASSERT(cond, what)                                                               \
    do {                                                                                      \
        if (!(cond)) {                                                                        \
            fprintf(stderr, "fuzz: property broken: %s (%s:%d)\n", what, __FILE__, __LINE__); \
            abort();                                                                          \
        }                                                                                     \
    } while (0)

/* The table's print of @p text loaded over the defaults, in a heap string (NULL: refused). */
typedef int (*fresh_fn)(struct cfg *c, void *target, struct cfg_error *e);

static char *load_and_print(fresh_fn fresh, void *target, const char *text, size_t len)
{
    static struct cfg c;
    struct cfg_error e;
    FUZZ_ASSERT(fresh(&c, target, &e) == 0, "the defaults load");
    char *copy = malloc(len + 1);
    FUZZ_ASSERT(copy != NULL, "memory");
    memcpy(copy, text, len);
    copy[len] = '\0';
    const int rc = cfg_load_text(&c, "fuzz.ini", copy, len, &e);
    char *out = NULL;
    if (rc == 0) {
        size_t n = 0;
        FILE *f = open_memstream(&out, &n);
        cfg_write(f, &c);
        fclose(f);
    } else {
        FUZZ_ASSERT(e.msg[0] != '\0' && strncmp(e.where, "fuzz.ini:", 9) == 0,
                    "a refusal says where and why");
    }
    free(copy);
    return out;
}

static int fresh_daemon(struct cfg *c, void *target, struct cfg_error *e)
{
    size_t n;
    const struct cfg_key *k = settings_table(&n);
    settings_defaults(target);
    return cfg_init(c, k, n, target, e);
}

static int fresh_sim(struct cfg *c, void *target, struct cfg_error *e)
{
    memset(target, 0, sizeof(struct sim_config));
    return sim_config_init(c, target, e);
}

static void round_trip(fresh_fn fresh, void *target, const uint8_t *data, size_t size)
{
    char *w1 = load_and_print(fresh, target, (const char *)data, size);
    if (!w1) {
        return;
    }
    char *w2 = load_and_print(fresh, target, w1, strlen(w1));
    FUZZ_ASSERT(w2 != NULL, "the printed configuration reloads");
    char *w3 = load_and_print(fresh, target, w2, strlen(w2));
    FUZZ_ASSERT(w3 != NULL && strcmp(w2, w3) == 0, "print, reload, print again: byte-equal");
    free(w1);
    free(w2);
    free(w3);
}

int fuzz_config(const uint8_t *data, size_t size)
{
    static struct daemon_settings ds;
    static struct sim_config ss;
    if (size > CFG_FILE_MAX) {
        return 0;
    }
    round_trip(fresh_daemon, &ds, data, size);
    round_trip(fresh_sim, &ss, data, size);
    return 0;
}

/* The decoders, one per type; @return what the decoder returned. */
/* @p naive: clean up only after a success, as the generated API suggests (LCM 1.5.3 leaves
 * the strings it read when a later field fails). */
#define DECODE(T, buf, len)                                  \
    do {                                                     \
        T m;                                                 \
        memset(&m, 0, sizeof m);                             \
        const int r = T##_decode(buf, 0, len, &m);           \
        if (r >= 0 || !naive) {                              \
            T##_decode_cleanup(&m);                          \
        }                                                    \
        return r;                                            \
    } while (0)

static int64_t fingerprint(enum msg_type t)
{
    switch (t) {
    case MSG_Q8_SAMPLE:
        return __pendulum_q8_sample_t_get_hash();
    case MSG_FORCE_CMD:
        return __pendulum_force_cmd_t_get_hash();
    case MSG_CTRL_STATUS:
        return __pendulum_ctrl_status_t_get_hash();
    case MSG_DRIVE_STATUS:
        return __pendulum_drive_status_t_get_hash();
    case MSG_PLANT_TRUTH:
        return __pendulum_plant_truth_t_get_hash();
    case MSG_OPERATOR_CMD:
        return __pendulum_operator_cmd_t_get_hash();
    case MSG_TYPE_COUNT:
        break;
    }
    return 0;
}

static int decode(enum msg_type t, const void *buf, int len, int naive)
{
    switch (t) {
    case MSG_Q8_SAMPLE:
        DECODE(pendulum_q8_sample_t, buf, len);
    case MSG_FORCE_CMD:
        DECODE(pendulum_force_cmd_t, buf, len);
    case MSG_CTRL_STATUS:
        DECODE(pendulum_ctrl_status_t, buf, len);
    case MSG_DRIVE_STATUS:
        DECODE(pendulum_drive_status_t, buf, len);
    case MSG_PLANT_TRUTH:
        DECODE(pendulum_plant_truth_t, buf, len);
    case MSG_OPERATOR_CMD:
        DECODE(pendulum_operator_cmd_t, buf, len);
    case MSG_TYPE_COUNT:
        break;
    }
    return -1;
}

int fuzz_messages(const uint8_t *data, size_t size)
{
    if (size < 1 || size > 65536) {
        return 0;
    }
    const enum msg_type t = (enum msg_type)(data[0] % MSG_TYPE_COUNT);
    const uint8_t *buf = data + 1;
    const int len = (int)(size - 1);
    /* FUZZ_RAW=1: the generated decoder without the guard, to see what it does alone. */
    static int raw = -1;
    if (raw < 0) {
        raw = getenv("FUZZ_RAW") != NULL;
    }
    if (raw) {
        decode(t, buf, len, 1);
        return 0;
    }
    if (!msg_check(t, buf, len)) {
        return 0;
    }
    const int r = decode(t, buf, len, 0);
    /* The fingerprint is the decoder's to check (big-endian, first 8 bytes). */
    uint64_t fp = 0;
    for (int i = 0; i < 8; i++) {
        fp = fp << 8 | buf[i];
    }
    FUZZ_ASSERT(r == len || (r < 0 && (int64_t)fp != fingerprint(t)),
                "a message msg_check passes decodes to exactly its length");
    return 0;
}
