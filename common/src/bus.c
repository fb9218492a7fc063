#include "pendulum/bus.h"

#include <poll.h>

int bus_drain(lcm_t *lcm, int max)
{
    struct pollfd p = {.fd = lcm_get_fileno(lcm), .events = POLLIN};
    int n = 0;
    while (n < max) {
        if (poll(&p, 1, 0) <= 0 || !(p.revents & POLLIN)) {
            break;
        }
        lcm_handle(lcm);
        n++;
    }
    return n;
}
