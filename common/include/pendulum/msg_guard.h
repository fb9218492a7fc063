/*
 * Checks an encoded LCM message before the generated C decoder sees it. LCM 1.5.3's decoder
 * (lcm_coretypes.h, __string_decode_array) mallocs a string's length as read from the buffer
 * before it checks that the bytes are there, and leaks that string when a later field fails:
 * a malformed message can ask for gigabytes. Messages with strings that arrive from the bus go
 * through msg_strings_fit first, and a failed decode is cleaned up.
 */
#ifndef PENDULUM_MSG_GUARD_H
#define PENDULUM_MSG_GUARD_H

#ifdef __cplusplus
extern "C" {
#endif

/**
 * @p n consecutive LCM strings start at byte @p offset of the encoded message @p buf of @p len
 * bytes (offset counted from the fingerprint). Each must have a length of at least 1 (the
 * terminating NUL) that fits in what remains, followed by @p tail more bytes after the last.
 * @return 1 when they do, 0 when the message must be dropped.
 */
int msg_strings_fit(const void *buf, int len, int offset, int n, int tail);

/* ---- every type of lcmtypes/: its layout, the longest legal message, and one check ---- */

enum msg_type {
    MSG_Q8_SAMPLE = 0,
    MSG_FORCE_CMD,
    MSG_CTRL_STATUS,
    MSG_DRIVE_STATUS,
    MSG_PLANT_TRUTH,
    MSG_OPERATOR_CMD,
    MSG_TYPE_COUNT,
};

#define MSG_STRINGS_MAX 2

/*
 * An encoded message (fingerprint included): @c head bytes, then @c nstrings consecutive LCM
 * strings (int32 length with the NUL, the bytes, the NUL), each at most @c string_max characters
 * (the limits stated in the .lcm files), then @c tail bytes. Every type of the project has its
 * strings in one run, which keeps this small; tests/lcm/test_codec.cc checks each row against
 * the generated encoder.
 */
struct msg_layout {
    const char *name;                    /* "ctrl_status_t" */
    int head;
    int nstrings;
    int string_max[MSG_STRINGS_MAX];     /* characters, without the NUL */
    int tail;
};

extern const struct msg_layout msg_layouts[MSG_TYPE_COUNT];

/** The largest legal encoded message of @p t, bytes (fingerprint included): the bound a
 *  receive path may put on a datagram of that channel before it allocates anything. */
int msg_max_size(enum msg_type t);

/**
 * The check before the generated decoder sees @p buf (@p len bytes, from the fingerprint): the
 * length is no more than msg_max_size, every string's length is in [1, string_max + 1] and ends
 * in its NUL inside the buffer, and the message ends exactly where its last field does. A
 * message that passes decodes without the decoder's unchecked allocation or its leak.
 * @return 1 when it may be decoded, 0 when it must be dropped (and counted).
 */
int msg_check(enum msg_type t, const void *buf, int len);

#ifdef __cplusplus
}
#endif

#endif
