"""The bus side of pendulum-web: one LCM subscription to every channel, handled on a thread of its
own (normal priority: nothing of it is in the daemon's way but the copy the kernel makes for one
more subscriber), feeding the page's model and the Foxglove server; and the operator commands the
console sends, signed with the bus key when there is one."""
import threading
import time

import demo_join
import pendulum_auth

# A burst (a lockstep run, a stall of this process) is queued, not dropped, up to this many
# messages; liblcm's default is 30.
QUEUE_CAPACITY = 20000


class Bus:
    def __init__(self, url, netns=None, sinks=(), key=None):
        """`sinks`: callables (channel, data, arrival) for every message. `netns`: a named
        network namespace (a demo's) in which the LCM sockets are opened."""
        self.sinks = list(sinks)
        self.key = key
        self.source = pendulum_auth.Source()
        self.lc, subs = demo_join.open_lcm(url, netns, [(".*", self._on)])
        self.sub = subs[0]
        self.sub.set_queue_capacity(QUEUE_CAPACITY)
        self.thread = None
        self.stopping = False
        self.errors = 0
        self.published = 0

    def _on(self, channel, data):
        arrival = time.time()
        for s in self.sinks:
            try:
                s(channel, data, arrival)
            except Exception:  # a bad message must not end the subscription
                self.errors += 1

    def start(self):
        self.thread = threading.Thread(target=self._run, name="lcm", daemon=True)
        self.thread.start()

    def _run(self):
        while not self.stopping:
            self.lc.handle_timeout(100)

    def send_command(self, command):
        """Publishes one operator command (operator_cmd_t.CMD_*) on PENDULUM_OPERATOR.
        @return its utime, us."""
        data = pendulum_auth.operator_command(command, self.key, self.source)
        self.lc.publish("PENDULUM_OPERATOR", data)
        self.published += 1
        return self.source.seq

    def close(self):
        self.stopping = True
        if self.thread:
            self.thread.join(timeout=2)
        if self.sub is not None:
            self.lc.unsubscribe(self.sub)
            self.sub = None
