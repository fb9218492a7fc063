/*
 * pendulum-pair: one lockstep run of the daemon and the simulator, as two fresh processes in a
 * network namespace of their own (loopback only, multicast routed on it), for tools/campaign.
 *
 *   pendulum-pair [--isolation auto|root|user] [--timeout S] [--log-dir DIR]
 *                 -- DAEMON [ARG...] -- SIMULATOR [ARG...]
 *   pendulum-pair --check [--isolation auto|root|user]
 *
 * It makes the namespace (as root unshare(CLONE_NEWNET); without root a user namespace as
 * well, where the kernel allows unprivileged ones), brings lo up with multicast and routes
 * 239.0.0.0/8 on it from 127.0.0.1, starts the daemon and waits for its READY=1 (sd_notify, on
 * a socket of its own), starts the simulator, waits for it to exit (its sim.duration), stops
 * the daemon with SIGTERM and prints one JSON line of where the wall time went. Everything a
 * run costs beside the control, in one exec: a Python driver per run took 60-100 ms to start
 * on this host, and `unshare`, `sh` and `ip` 13-20 ms.
 *
 * Nothing outlives it: the programs get SIGKILL when it goes (PR_SET_PDEATHSIG), and it stops
 * them and goes when its own parent does (a campaign's worker killed mid-run).
 *
 * Exit status: 0 both programs exited 0; 1 one did not (or the daemon never got ready);
 * 2 no namespace could be made (the reason on stderr); 64 bad command line; 124 --timeout.
 */
#include <errno.h>
#include <fcntl.h>
#include <linux/rtnetlink.h>
#include <net/if.h>
#include <arpa/inet.h>
#include <poll.h>
#include <sched.h>
#include <signal.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#define PROG "pendulum-pair"
/* Abstract, so inside the run's own network namespace: every run may use the same name. */
#define NOTIFY_NAME "@pendulum-pair"
#define READY_TIMEOUT_NS 10000000000LL
#define STOP_TIMEOUT_NS 5000000000LL

enum isolation { ISO_AUTO, ISO_ROOT, ISO_USER };

struct pair_opts {
    enum isolation iso;
    int check;             /* --check: make the namespace, run nothing */
    double timeout;        /* s of wall time for the whole run, 0: none */
    const char *log_dir;   /* the programs' output, NULL: this process's own */
    char **daemon, **sim;  /* argv of each, NULL-terminated */
};

static volatile sig_atomic_t stop_flag;

static void on_stop(int sig)
{
    stop_flag = sig;
}

static void on_chld(int sig)
{
    (void)sig; /* only to end the wait in ppoll() */
}

static int64_t mono_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

static void usage(FILE *f)
{
    fprintf(f,
            "usage: " PROG " [--isolation auto|root|user] [--timeout S] [--log-dir DIR]\n"
            "                     -- DAEMON [ARG...] -- SIMULATOR [ARG...]\n"
            "       " PROG " --check [--isolation auto|root|user]\n"
            "One lockstep run of pendulumd and pendulum-sim in a network namespace of its own:\n"
            "lo up with multicast and 239.0.0.0/8 routed on it from 127.0.0.1; the daemon first,\n"
            "until its READY=1 (NOTIFY_SOCKET), then the simulator until it exits, then SIGTERM\n"
            "to the daemon. Prints one JSON line: setup_us, daemon_ready_us, sim_us, stop_us,\n"
            "daemon_status, sim_status (exit status, or 128 + the signal).\n\n"
            "  --isolation auto|root|user  root: a network namespace (needs CAP_SYS_ADMIN);\n"
            "                        user: a user namespace with it (unprivileged, where the\n"
            "                        kernel allows); auto (default): root when run as root\n"
            "  --timeout S           give up after S s of wall time: both killed, exit 124\n"
            "  --log-dir DIR         each program's output into DIR/NAME.log (NAME: its file name)\n"
            "  --check               make the namespace and exit: 0 it can be made, 2 not (why)\n"
            "  --help                this text\n\n"
            "exit status: 0 both exited 0, 1 one did not, 2 no namespace (reason on stderr),\n"
            "64 bad command line, 124 timed out. SIGTERM, or the parent's death, stops both.\n");
}

static int parse(struct pair_opts *o, int argc, char **argv)
{
    memset(o, 0, sizeof *o);
    int i = 1;
    for (; i < argc && strcmp(argv[i], "--") != 0; i++) {
        if (!strcmp(argv[i], "--help")) {
            usage(stdout);
            exit(0);
        } else if (!strcmp(argv[i], "--isolation") && i + 1 < argc) {
            const char *v = argv[++i];
            if (!strcmp(v, "auto")) {
                o->iso = ISO_AUTO;
            } else if (!strcmp(v, "root")) {
                o->iso = ISO_ROOT;
            } else if (!strcmp(v, "user")) {
                o->iso = ISO_USER;
            } else {
                fprintf(stderr, PROG ": --isolation %s: auto, root or user\n", v);
                return -1;
            }
        } else if (!strcmp(argv[i], "--timeout") && i + 1 < argc) {
            char *end;
            o->timeout = strtod(argv[++i], &end);
            if (*end || !(o->timeout >= 0)) {
                fprintf(stderr, PROG ": --timeout %s: seconds, >= 0\n", argv[i]);
                return -1;
            }
        } else if (!strcmp(argv[i], "--log-dir") && i + 1 < argc) {
            o->log_dir = argv[++i];
        } else if (!strcmp(argv[i], "--check")) {
            o->check = 1;
        } else {
            fprintf(stderr, PROG ": unknown option or missing value: %s\n", argv[i]);
            return -1;
        }
    }
    if (o->check && i >= argc) {
        return 0;
    }
    /* -- DAEMON... -- SIM...: the second "--" ends the daemon's arguments. */
    if (i >= argc || i + 1 >= argc) {
        fprintf(stderr, PROG ": expected -- DAEMON [ARG...] -- SIMULATOR [ARG...]\n");
        return -1;
    }
    o->daemon = &argv[i + 1];
    int j = i + 1;
    while (j < argc && strcmp(argv[j], "--") != 0) {
        j++;
    }
    if (j >= argc - 1 || j == i + 1) {
        fprintf(stderr, PROG ": expected -- DAEMON [ARG...] -- SIMULATOR [ARG...]\n");
        return -1;
    }
    argv[j] = NULL;
    o->sim = &argv[j + 1];
    return 0;
}

/* ---- the namespace ---- */

static int write_file(const char *path, const char *text)
{
    int fd = open(path, O_WRONLY | O_CLOEXEC);
    if (fd < 0) {
        return -1;
    }
    ssize_t n = write(fd, text, strlen(text));
    int saved = errno;
    close(fd);
    errno = saved;
    return n == (ssize_t)strlen(text) ? 0 : -1;
}

/* @return 0, or -1 with the reason in @p why. */
static int make_netns(enum isolation iso, char *why, size_t n)
{
    if (iso == ISO_AUTO) {
        iso = geteuid() == 0 ? ISO_ROOT : ISO_USER;
    }
    if (iso == ISO_ROOT) {
        if (unshare(CLONE_NEWNET) != 0) {
            snprintf(why, n, "unshare(CLONE_NEWNET): %s (as root, or --isolation user)",
                     strerror(errno));
            return -1;
        }
        return 0;
    }
    const uid_t uid = geteuid();
    const gid_t gid = getegid();
    if (unshare(CLONE_NEWUSER | CLONE_NEWNET) != 0) {
        snprintf(why, n,
                 "unshare(CLONE_NEWUSER | CLONE_NEWNET): %s: this kernel does not let an "
                 "unprivileged user make a namespace (kernel.unprivileged_userns_clone, "
                 "user.max_user_namespaces); run as root",
                 strerror(errno));
        return -1;
    }
    /* Root inside: the one that may bring lo up and add the route. */
    char map[64];
    snprintf(map, sizeof map, "0 %u 1\n", (unsigned)uid);
    if (write_file("/proc/self/setgroups", "deny") != 0 ||
        write_file("/proc/self/uid_map", map) != 0) {
        snprintf(why, n, "the user namespace's uid map: %s", strerror(errno));
        return -1;
    }
    snprintf(map, sizeof map, "0 %u 1\n", (unsigned)gid);
    if (write_file("/proc/self/gid_map", map) != 0) {
        snprintf(why, n, "the user namespace's gid map: %s", strerror(errno));
        return -1;
    }
    return 0;
}

static int lo_up(char *why, size_t n)
{
    int fd = socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    if (fd < 0) {
        snprintf(why, n, "socket: %s", strerror(errno));
        return -1;
    }
    struct ifreq ifr;
    memset(&ifr, 0, sizeof ifr);
    snprintf(ifr.ifr_name, sizeof ifr.ifr_name, "lo");
    int rc = ioctl(fd, SIOCGIFFLAGS, &ifr);
    if (rc == 0) {
        ifr.ifr_flags |= IFF_UP | IFF_MULTICAST;
        rc = ioctl(fd, SIOCSIFFLAGS, &ifr);
    }
    if (rc != 0) {
        snprintf(why, n, "lo up with multicast: %s", strerror(errno));
    }
    close(fd);
    return rc;
}

static void add_attr(struct nlmsghdr *h, int type, const void *data, size_t len)
{
    struct rtattr *a = (struct rtattr *)((char *)h + NLMSG_ALIGN(h->nlmsg_len));
    a->rta_type = (unsigned short)type;
    a->rta_len = (unsigned short)RTA_LENGTH(len);
    memcpy(RTA_DATA(a), data, len);
    h->nlmsg_len = NLMSG_ALIGN(h->nlmsg_len) + RTA_ALIGN(a->rta_len);
}

/* ip route replace 239.0.0.0/8 dev lo src 127.0.0.1: without the source, datagrams leave as
 * 0.0.0.0 (tools/lib/pendulum_bus.py says why that matters). */
static int multicast_route(char *why, size_t n)
{
    struct {
        struct nlmsghdr h;
        struct rtmsg r;
        char attrs[64];
    } req;
    memset(&req, 0, sizeof req);
    req.h.nlmsg_len = NLMSG_LENGTH(sizeof req.r);
    req.h.nlmsg_type = RTM_NEWROUTE;
    req.h.nlmsg_flags = NLM_F_REQUEST | NLM_F_CREATE | NLM_F_REPLACE | NLM_F_ACK;
    req.h.nlmsg_seq = 1;
    req.r.rtm_family = AF_INET;
    req.r.rtm_dst_len = 8;
    req.r.rtm_table = RT_TABLE_MAIN;
    req.r.rtm_protocol = RTPROT_BOOT;
    req.r.rtm_scope = RT_SCOPE_LINK;
    req.r.rtm_type = RTN_UNICAST;
    struct in_addr dst, src;
    inet_pton(AF_INET, "239.0.0.0", &dst);
    inet_pton(AF_INET, "127.0.0.1", &src);
    const uint32_t lo = if_nametoindex("lo");
    add_attr(&req.h, RTA_DST, &dst, sizeof dst);
    add_attr(&req.h, RTA_OIF, &lo, sizeof lo);
    add_attr(&req.h, RTA_PREFSRC, &src, sizeof src);

    int fd = socket(AF_NETLINK, SOCK_RAW | SOCK_CLOEXEC, NETLINK_ROUTE);
    if (fd < 0) {
        snprintf(why, n, "netlink: %s", strerror(errno));
        return -1;
    }
    struct sockaddr_nl sa = {.nl_family = AF_NETLINK};
    int rc = -1;
    char buf[512];
    if (sendto(fd, &req, req.h.nlmsg_len, 0, (struct sockaddr *)&sa, sizeof sa) < 0) {
        snprintf(why, n, "the multicast route: %s", strerror(errno));
    } else {
        ssize_t got = recv(fd, buf, sizeof buf, 0);
        const struct nlmsghdr *h = (const struct nlmsghdr *)buf;
        if (got >= (ssize_t)NLMSG_LENGTH(sizeof(struct nlmsgerr)) && h->nlmsg_type == NLMSG_ERROR) {
            const struct nlmsgerr *e = NLMSG_DATA(h);
            if (e->error == 0) {
                rc = 0;
            } else {
                snprintf(why, n, "the multicast route: %s", strerror(-e->error));
            }
        } else {
            snprintf(why, n, "the multicast route: no answer from the kernel");
        }
    }
    close(fd);
    return rc;
}

/* ---- the programs ---- */

static int notify_socket(void)
{
    int fd = socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
    if (fd < 0) {
        return -1;
    }
    struct sockaddr_un sa;
    memset(&sa, 0, sizeof sa);
    sa.sun_family = AF_UNIX;
    const size_t len = strlen(NOTIFY_NAME);
    memcpy(sa.sun_path, NOTIFY_NAME, len);
    sa.sun_path[0] = '\0';
    if (bind(fd, (struct sockaddr *)&sa, (socklen_t)(offsetof(struct sockaddr_un, sun_path) + len))
        != 0) {
        close(fd);
        return -1;
    }
    return fd;
}

static pid_t start(char **argv, const char *log_dir, int notify)
{
    char log[4096] = "";
    if (log_dir) {
        const char *base = strrchr(argv[0], '/');
        snprintf(log, sizeof log, "%s/%s.log", log_dir, base ? base + 1 : argv[0]);
    }
    const pid_t parent = getpid();
    pid_t pid = fork();
    if (pid != 0) {
        return pid;
    }
    /* The child: gone with this process, however it goes. */
    prctl(PR_SET_PDEATHSIG, SIGKILL);
    if (getppid() != parent) {
        _exit(127);
    }
    sigset_t none;
    sigemptyset(&none);
    signal(SIGTERM, SIG_DFL);
    signal(SIGINT, SIG_DFL);
    signal(SIGCHLD, SIG_DFL);
    sigprocmask(SIG_SETMASK, &none, NULL);
    if (log[0]) {
        int fd = open(log, O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
        if (fd >= 0) {
            dup2(fd, 1);
            dup2(fd, 2);
        }
    }
    if (notify) {
        setenv("NOTIFY_SOCKET", NOTIFY_NAME, 1);
    } else {
        unsetenv("NOTIFY_SOCKET");
    }
    execv(argv[0], argv);
    fprintf(stderr, PROG ": %s: %s\n", argv[0], strerror(errno));
    _exit(127);
}

static int status_of(int ws)
{
    return WIFEXITED(ws) ? WEXITSTATUS(ws) : 128 + WTERMSIG(ws);
}

/* The signal mask while waiting: SIGCHLD, SIGTERM and SIGINT are blocked everywhere else, so
 * that one arriving between waitpid() and the wait ends the wait rather than being missed. */
static sigset_t wait_mask;

/* Waits for @p pid until @p deadline_ns (0: none) or a stop; with @p notify >= 0, returns as
 * soon as READY=1 arrives there too. @return 1 exited (*ws set), 2 ready, 0 deadline or stop. */
static int wait_for(pid_t pid, int *ws, int notify, int64_t deadline_ns)
{
    for (;;) {
        pid_t r = waitpid(pid, ws, WNOHANG);
        if (r == pid) {
            return 1;
        }
        const int64_t now = mono_ns();
        if (stop_flag || (deadline_ns && now >= deadline_ns)) {
            return 0;
        }
        if (notify >= 0) {
            char buf[4096];
            ssize_t got = recv(notify, buf, sizeof buf - 1, 0);
            if (got > 0) {
                buf[got] = '\0';
                /* One datagram may carry several assignments, one a line. */
                for (char *line = strtok(buf, "\n"); line; line = strtok(NULL, "\n")) {
                    if (!strcmp(line, "READY=1")) {
                        return 2;
                    }
                }
                continue;
            }
        }
        /* Ended by SIGCHLD, a stop, a datagram or the deadline. */
        int64_t left = deadline_ns ? deadline_ns - now : 1000000000LL;
        if (left > 1000000000LL) {
            left = 1000000000LL;
        }
        const struct timespec ts = {.tv_sec = left / 1000000000LL, .tv_nsec = left % 1000000000LL};
        struct pollfd p = {.fd = notify, .events = POLLIN};
        ppoll(&p, notify >= 0 ? 1 : 0, &ts, &wait_mask);
    }
}

static void stop_child(pid_t pid, int *ws)
{
    kill(pid, SIGTERM);
    if (wait_for(pid, ws, -1, mono_ns() + STOP_TIMEOUT_NS) != 1) {
        kill(pid, SIGKILL);
        waitpid(pid, ws, 0);
    }
}

int main(int argc, char **argv)
{
    struct pair_opts o;
    if (parse(&o, argc, argv) != 0) {
        usage(stderr);
        return 64;
    }
    const int64_t t0 = mono_ns();
    const int64_t deadline = o.timeout > 0 ? t0 + (int64_t)(o.timeout * 1e9) : 0;
    /* Gone with the caller: SIGTERM, which stops both programs on the way out. */
    const pid_t parent = getppid();
    sigset_t block;
    sigemptyset(&block);
    sigaddset(&block, SIGCHLD);
    sigaddset(&block, SIGTERM);
    sigaddset(&block, SIGINT);
    sigprocmask(SIG_BLOCK, &block, &wait_mask);
    sigdelset(&wait_mask, SIGCHLD);
    sigdelset(&wait_mask, SIGTERM);
    sigdelset(&wait_mask, SIGINT);
    signal(SIGTERM, on_stop);
    signal(SIGINT, on_stop);
    signal(SIGCHLD, on_chld);
    prctl(PR_SET_PDEATHSIG, SIGTERM);
    if (getppid() != parent) {
        return 1;
    }

    char why[512];
    if (make_netns(o.iso, why, sizeof why) != 0 || lo_up(why, sizeof why) != 0 ||
        multicast_route(why, sizeof why) != 0) {
        fprintf(stderr, PROG ": no network namespace for the run: %s\n", why);
        return 2;
    }
    if (o.check) {
        return 0;
    }
    const int notify = notify_socket();
    if (notify < 0) {
        fprintf(stderr, PROG ": the notify socket: %s\n", strerror(errno));
        return 2;
    }
    const int64_t t_setup = mono_ns();

    int dws = 0, sws = 0, timed_out = 0, ready = 0;
    int d_exited = 0, s_exited = 0;
    int64_t t_ready = 0, t_sim = 0, t_stop = 0;
    pid_t sim = -1;
    const pid_t daemon = start(o.daemon, o.log_dir, 1);
    if (daemon < 0) {
        fprintf(stderr, PROG ": fork: %s\n", strerror(errno));
        return 1;
    }
    const int64_t ready_by = deadline && deadline < t_setup + READY_TIMEOUT_NS
                                 ? deadline : t_setup + READY_TIMEOUT_NS;
    int r = wait_for(daemon, &dws, notify, ready_by);
    t_ready = mono_ns();
    if (r == 1) {
        d_exited = 1;
        fprintf(stderr, PROG ": %s exited (status %d) before it was ready\n", o.daemon[0],
                status_of(dws));
    } else if (r == 0) {
        timed_out = deadline && mono_ns() >= deadline;
        if (!stop_flag && !timed_out) {
            fprintf(stderr, PROG ": %s not ready within %lld s\n", o.daemon[0],
                    READY_TIMEOUT_NS / 1000000000LL);
        }
    } else {
        ready = 1;
        sim = start(o.sim, o.log_dir, 0);
        r = sim < 0 ? 0 : wait_for(sim, &sws, -1, deadline);
        t_sim = mono_ns();
        if (r == 1) {
            s_exited = 1;
        } else {
            timed_out = deadline && mono_ns() >= deadline;
            if (sim > 0) {
                stop_child(sim, &sws);
                s_exited = 1;
            }
        }
    }
    if (!d_exited) {
        stop_child(daemon, &dws);
        d_exited = 1;
    }
    t_stop = mono_ns();
    close(notify);

    printf("{\"setup_us\": %lld, \"daemon_ready_us\": %lld, \"sim_us\": %lld, \"stop_us\": %lld, "
           "\"daemon_status\": %d, \"sim_status\": %s%d, \"ready\": %s, \"timed_out\": %s}\n",
           (long long)((t_setup - t0) / 1000), (long long)((t_ready - t_setup) / 1000),
           (long long)(ready ? (t_sim - t_ready) / 1000 : 0),
           (long long)((t_stop - (ready ? t_sim : t_ready)) / 1000), status_of(dws),
           "", s_exited ? status_of(sws) : -1, ready ? "true" : "false",
           timed_out ? "true" : "false");
    fflush(stdout);
    if (timed_out) {
        return 124;
    }
    if (stop_flag) {
        return 128 + stop_flag;
    }
    return ready && s_exited && status_of(sws) == 0 && status_of(dws) == 0 ? 0 : 1;
}
