"""tools/ctl: sends one operator command (operator_cmd_t) to pendulumd and, with --wait, waits for
the event (ctrl_event_t) the daemon publishes when the command changes its mode or reason.

Command names are the generated type's CMD_* constants (fault-reset is CMD_FAULT_RESET), mode
names ctrl_status_t's MODE_*: nothing here restates them. The bus is --lcm-url, else
$LCM_DEFAULT_URL, else liblcm's default, as for tools/spy; with --demo [RUN], the bus of a
running tools/demo (the newest without RUN), inside its network namespace, signed with its bus
key when it has one.

Exit status: 0 sent (and with --wait, an event answered it), 1 no event within --wait (or no
demo to join), 64 bad command line.
"""
import argparse
import os
import select
import sys
import time

import demo_join
import pendulum_auth
from pendulum import ctrl_event_t, ctrl_status_t, operator_cmd_t

EX_USAGE = 64


def names(cls, prefix):
    """{value: NAME} of a generated type's constants with this prefix."""
    return {getattr(cls, k): k[len(prefix):] for k in dir(cls) if k.startswith(prefix)}


COMMANDS = {v.lower().replace("_", "-"): k for k, v in names(operator_cmd_t, "CMD_").items()}
MODES = names(ctrl_status_t, "MODE_")


class Parser(argparse.ArgumentParser):
    def error(self, message):
        self.print_usage(sys.stderr)
        print("ctl: " + message, file=sys.stderr)
        sys.exit(EX_USAGE)


def event_line(e):
    line = "t=%.3f s %s -> %s" % (e.t, MODES.get(e.from_mode, e.from_mode),
                                  MODES.get(e.to_mode, e.to_mode))
    if e.reason:
        line += ": " + e.reason
    if e.fault_code:
        line += " (fault 0x%x)" % e.fault_code
    if e.command:
        line += " [%s]" % names(operator_cmd_t, "CMD_").get(e.command, e.command)
    return line


def main(argv):
    argv, demo = demo_join.split_demo_option(argv, list(COMMANDS) + ["events"])
    p = Parser(prog="tools/ctl", description=__doc__.split("\n\n")[0],
               epilog="--demo [RUN]: the bus of a running tools/demo (the newest without RUN; "
                      "--demo=RUN names one)")
    p.add_argument("command", choices=sorted(COMMANDS) + ["events"])
    p.add_argument("--lcm-url", default=os.environ.get("LCM_DEFAULT_URL"))
    p.add_argument("--wait", type=float, default=0.0, metavar="S",
                   help="wait up to S seconds for the event that answers the command")
    p.add_argument("--key-file", default=os.environ.get("PENDULUM_KEY_FILE", ""), metavar="F",
                   help="sign the command with the bus key (auth.key_file of the daemon; "
                        "default $PENDULUM_KEY_FILE)")
    a = p.parse_args(argv)
    netns = None
    if demo is not None:
        try:
            info = demo_join.find(demo or None)
        except demo_join.JoinError as e:
            print("ctl: %s" % e, file=sys.stderr)
            return 1
        netns, a.lcm_url = info["netns"], info.get("lcm_url") or a.lcm_url
        a.key_file = a.key_file or info.get("key_file", "")
    try:
        key = pendulum_auth.load_key(a.key_file)
    except pendulum_auth.KeyError_ as e:
        print("ctl: key: %s" % e, file=sys.stderr)
        return EX_USAGE
    events = []
    lc, _ = demo_join.open_lcm(a.lcm_url, netns, [
        ("PENDULUM_EVENT", lambda ch, data: events.append(ctrl_event_t.decode(data)))])
    if a.command == "events":
        try:
            while True:
                lc.handle()
                while events:
                    print(event_line(events.pop(0)), flush=True)
        except KeyboardInterrupt:
            return 0
    command = COMMANDS[a.command]
    lc.publish("PENDULUM_OPERATOR", pendulum_auth.operator_command(command, key))
    if a.wait <= 0:
        return 0
    end = time.monotonic() + a.wait
    while time.monotonic() < end:
        r, _, _ = select.select([lc.fileno()], [], [], max(0.0, end - time.monotonic()))
        if r:
            lc.handle()
        for e in events:
            if e.command == command:
                print(event_line(e))
                return 0
    print("ctl: no event answered %s within %g s" % (a.command, a.wait), file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
