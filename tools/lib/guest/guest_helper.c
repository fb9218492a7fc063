/* The guest init's two system calls that have no command on the host (no kmod there):
 *   guest_helper load FILE.ko...   finit_module(2) each file in order; modules built in or
 *                                  already loaded count as loaded
 *   guest_helper poweroff          sync(2), then reboot(2) with RB_POWER_OFF (PID 1 must not exit)
 * Exit 0 on success, 1 with a message naming the module and the error otherwise, 64 on bad usage.
 * Built on demand by tools/lib/guest/setup.sh.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <string.h>
#include <sys/reboot.h>
#include <sys/syscall.h>
#include <unistd.h>

static int helper_load(int n, char **paths)
{
	for (int i = 0; i < n; i++) {
		int fd = open(paths[i], O_RDONLY | O_CLOEXEC);
		if (fd < 0) {
			fprintf(stderr, "guest_helper: %s: %s\n", paths[i], strerror(errno));
			return 1;
		}
		long r = syscall(SYS_finit_module, fd, "", 0);
		int err = errno;
		close(fd);
		if (r != 0 && err != EEXIST) {
			fprintf(stderr, "guest_helper: finit_module %s: %s\n", paths[i], strerror(err));
			return 1;
		}
	}
	return 0;
}

int main(int argc, char **argv)
{
	if (argc >= 2 && strcmp(argv[1], "load") == 0)
		return helper_load(argc - 2, argv + 2);
	if (argc == 2 && strcmp(argv[1], "poweroff") == 0) {
		sync();
		reboot(RB_POWER_OFF);
		perror("guest_helper: reboot");
		return 1;
	}
	fprintf(stderr, "usage: guest_helper load FILE.ko... | guest_helper poweroff\n");
	return 64;
}
