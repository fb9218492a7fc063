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

#ifdef __cplusplus
}
#endif

#endif
