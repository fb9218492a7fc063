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
