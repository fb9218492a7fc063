/* LD_PRELOAD shim for the user-mode-linux kernel binary (never for guest programs).
 *
 * Why: UML 6.1 saves a fixed 832-byte XSAVE area per guest task and hands it to
 * ptrace(PTRACE_SETREGSET, NT_X86_XSTATE). A host kernel whose CPU has AVX-512 and AMX wants the
 * whole area (11008 bytes here) and answers EFAULT to anything shorter, and UML panics at its
 * first guest process ("ptrace set fp regs failed, errno = 14"). Upstream UML sizes the area at
 * run time only from 6.13 on.
 *
 * What: every short GETREGSET of the XSAVE area is done at full size into a copy kept for the
 * caller's buffer (one buffer per guest task in UML), and the caller gets its first bytes; a short
 * SETREGSET writes the caller's bytes over that kept copy and sets the whole. So each guest task
 * keeps its own upper vector state (ZMM, AMX) across task switches, and UML sees its 832 bytes.
 * A task whose buffer has no kept copy yet (a fresh fork) starts from its host process's current
 * state. Limit: a guest signal handler that itself uses AVX-512 can clobber the interrupted code's
 * upper registers (UML builds signal frames from the 832 bytes only): keep handlers trivial.
 *
 * Built on demand by tools/lib/guest/setup.sh: cc -shared -fPIC -O2 -o xstate_shim.so -ldl
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <elf.h>
#include <errno.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ptrace.h>
#include <sys/syscall.h>
#include <sys/uio.h>
#include <unistd.h>

#ifndef NT_X86_XSTATE
#define NT_X86_XSTATE 0x202
#endif

enum { SHIM_SLOTS = 8192, SHIM_PROBE = 1 << 16 };

struct shim_slot {
	void *key;      /* the caller's buffer: one per guest task */
	uint8_t *full;  /* the whole XSAVE area of that task as last read or written */
};

static struct shim_slot shim_slots[SHIM_SLOTS];
static size_t shim_full_size; /* the host's XSAVE regset size, learnt on first use */

static long shim_raw(long req, pid_t pid, void *addr, void *data)
{
	return syscall(SYS_ptrace, req, pid, addr, data);
}

/* Open addressing on the buffer's address; a full table degrades to no kept copy (slot NULL). */
static struct shim_slot *shim_slot(void *key, int create)
{
	size_t h = ((uintptr_t)key >> 4) * 0x9E3779B97F4A7C15ull;
	for (size_t i = 0; i < SHIM_SLOTS; i++) {
		struct shim_slot *s = &shim_slots[(h + i) % SHIM_SLOTS];
		if (s->key == key)
			return s;
		if (s->key == NULL) {
			if (!create)
				return NULL;
			s->full = malloc(shim_full_size);
			if (s->full == NULL)
				return NULL;
			s->key = key;
			return s;
		}
	}
	return NULL;
}

static int shim_learn_size(pid_t pid)
{
	if (shim_full_size)
		return 0;
	void *probe = malloc(SHIM_PROBE);
	struct iovec iov = { probe, SHIM_PROBE };
	long r = probe ? shim_raw(PTRACE_GETREGSET, pid, (void *)NT_X86_XSTATE, &iov) : -1;
	if (r == 0)
		shim_full_size = iov.iov_len;
	free(probe);
	return r == 0 ? 0 : -1;
}

static long shim_getregset(pid_t pid, struct iovec *iov)
{
	if (shim_learn_size(pid) != 0 || iov->iov_len >= shim_full_size)
		return shim_raw(PTRACE_GETREGSET, pid, (void *)NT_X86_XSTATE, iov);
	struct shim_slot *s = shim_slot(iov->iov_base, 1);
	uint8_t *full = s ? s->full : malloc(shim_full_size);
	if (full == NULL) {
		errno = ENOMEM;
		return -1;
	}
	struct iovec whole = { full, shim_full_size };
	long r = shim_raw(PTRACE_GETREGSET, pid, (void *)NT_X86_XSTATE, &whole);
	if (r == 0)
		memcpy(iov->iov_base, full, iov->iov_len);
	if (s == NULL)
		free(full);
	return r;
}

static long shim_setregset(pid_t pid, struct iovec *iov)
{
	if (shim_learn_size(pid) != 0 || iov->iov_len >= shim_full_size)
		return shim_raw(PTRACE_SETREGSET, pid, (void *)NT_X86_XSTATE, iov);
	struct shim_slot *s = shim_slot(iov->iov_base, 0);
	int fresh = (s == NULL);
	if (fresh)
		s = shim_slot(iov->iov_base, 1);
	uint8_t *full = s ? s->full : malloc(shim_full_size);
	if (full == NULL) {
		errno = ENOMEM;
		return -1;
	}
	if (fresh) {
		struct iovec whole = { full, shim_full_size };
		long r = shim_raw(PTRACE_GETREGSET, pid, (void *)NT_X86_XSTATE, &whole);
		if (r != 0) {
			if (s == NULL)
				free(full);
			return r;
		}
	}
	memcpy(full, iov->iov_base, iov->iov_len);
	struct iovec whole = { full, shim_full_size };
	long r = shim_raw(PTRACE_SETREGSET, pid, (void *)NT_X86_XSTATE, &whole);
	if (s == NULL)
		free(full);
	return r;
}

long ptrace(enum __ptrace_request req, ...)
{
	static long (*real)(enum __ptrace_request, ...);
	va_list ap;
	va_start(ap, req);
	pid_t pid = va_arg(ap, pid_t);
	void *addr = va_arg(ap, void *);
	void *data = va_arg(ap, void *);
	va_end(ap);

	if ((req == PTRACE_GETREGSET || req == PTRACE_SETREGSET) &&
	    (uintptr_t)addr == NT_X86_XSTATE && data != NULL) {
		struct iovec *iov = data;
		return req == PTRACE_GETREGSET ? shim_getregset(pid, iov) : shim_setregset(pid, iov);
	}
	if (real == NULL)
		real = (long (*)(enum __ptrace_request, ...))dlsym(RTLD_NEXT, "ptrace");
	return real(req, pid, addr, data);
}
