/*
 * Fuzz targets with libFuzzer's signature: one input, no state kept between inputs, abort() on
 * a broken property. tests/fuzz/fuzz_driver.c runs them by random mutation in ctest (built
 * with ASan and UBSan in every preset); tools/fuzz builds them with clang's libFuzzer.
 */
#ifndef PENDULUM_FUZZ_TARGETS_H
#define PENDULUM_FUZZ_TARGETS_H

#include <stddef.h>
#include <stdint.h>

/* The INI parser over the daemon's and the simulator's tables: whatever parses is written,
 * reloaded and written again, and the second and third prints must be byte-equal. */
int fuzz_config(const uint8_t *data, size_t size);

/* The first byte picks a type of lcmtypes/, the rest is the encoded message: msg_check, then the
 * generated decoder; a message msg_check passes must decode to exactly its length. */
int fuzz_messages(const uint8_t *data, size_t size);

#endif
