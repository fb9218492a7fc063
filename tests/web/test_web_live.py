"""The web view against a real real-time run, as a user gets it: `tools/demo --drive lcm --web`
(demo.py as tools/demo starts it), a real headless Chromium on the page, the demo joined from
outside (a recorder on its bus and tools/ctl --demo, inside its named network namespace).

Checked: the demo's first lines say how to join it; the page loads without a console error;
the rod angle the page drew (read back from the canvas with its sample's utime) is within
2 degrees of PENDULUM_TRUTH at that time, in the swing-up and while balancing; the charts
advance; without a login the console is read-only and forged commands (from the page without
a cookie, from another Origin, naming another Host) are refused with 401/403 and put nothing on
the bus; with the login URL's session, STOP stops the daemon and its event appears on the page;
tools/ctl --demo=RUN start and stop work from outside; the Foxglove server's advertise,
subscribe and message flow; after the run the namespace is gone and run.mcap holds every
message of run.lcmlog, per channel, under valid JSON Schemas. The screenshots stay in the run
folder (build/test-runs/web-live/web.png, web-stopped.png)."""
import asyncio
import json
import math
import os
import shutil
import subprocess
import time

import numpy as np
import pytest

import demo_join
import pendulum_testlib as tl
import web_browser
import web_testlib as wt

OUT = os.path.join(tl.build_dir(), "test-runs", "web-live")
CTL = os.path.join(tl.source_dir(), "tools", "ctl")
DURATION = 26

pytestmark = [
    pytest.mark.skipif(not tl.can_make_netns(), reason="missing: netns (root and ip)"),
    pytest.mark.skipif(web_browser.missing() is not None, reason=str(web_browser.missing())),
]


def js(driver, code):
    return driver.execute_script(code)


def wait_for(cond, timeout, step=0.1):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        v = cond()
        if v:
            return v
        time.sleep(step)
    return cond()


def truth_angle_at(watch, utime):
    """PENDULUM_TRUTH's rod angle at `utime`, interpolated between the two truths around it."""
    tr = list(watch.rec.truth)
    u = np.array([m.utime for m in tr], dtype=float)
    q2 = np.unwrap(np.array([m.x[1] for m in tr]))
    assert len(u) > 10 and u[0] <= utime <= u[-1], (utime, u[:1], u[-1:])
    return float(np.interp(utime, u, q2))


def read_drawn(driver):
    d = js(driver, "const r = document.getElementById('rig'); "
                   "return [r.dataset.angle, r.dataset.utime];")
    if not d[0]:
        return None
    return float(d[0]), int(d[1])


def mode_now(watch):
    m = watch.rec.mode()
    return watch.rec.ctrl[-1].mode_name if m is not None else None


def page_events(driver):
    return js(driver, "return document.getElementById('events').innerText")


def ctl(run, *args):
    r = subprocess.run([CTL, f"--demo={run}", *args], capture_output=True, text=True, timeout=30)
    return r.returncode, r.stdout + r.stderr


@pytest.fixture(scope="module")
def demo():
    shutil.rmtree(OUT, ignore_errors=True)
    # The card is hardware on a rig: here its emulation runs under SCHED_FIFO, so that the
    # browser's and the other tests' load does not starve the plant the page is compared with.
    d = wt.DemoRun(OUT, "--drive", "lcm", "--web", "--web-hold", "0", "--duration",
                   str(DURATION), "--sim-set", "sim.rt_priority=40",
                   "--set", "supervisor.arm_at_start=false")
    yield d
    d.stop()


def test_live_view(demo):
    run = demo.wait_line(r"join this run from another terminal \(run (\S+), network namespace "
                         r"(\S+);", 30)
    name, netns = run.group(1), run.group(2)
    url = demo.wait_line(r"\[demo\] live view: (http://127\.0\.0\.1:\d+/)", 30).group(1)
    login_url = demo.wait_line(r"\[demo\] login \(console buttons\): (\S+)", 5).group(1)
    fox_port = int(demo.wait_line(r"\[demo\] Foxglove: ws://127\.0\.0\.1:(\d+)", 5).group(1))
    demo.wait_line(r"tools/ctl --demo=%s stop" % name, 1)
    assert netns in subprocess.run(["ip", "netns", "list"], capture_output=True,
                                   text=True).stdout
    info = demo_join.find(name)
    watch = wt.BusWatch(info)
    origin = url.rstrip("/")
    try:
        with web_browser.Browser() as b:
            d = b.driver
            d.get(url)
            assert wait_for(lambda: read_drawn(d), 15), "the page drew no sample"
            assert mode_now(watch) == "WAITING", watch.rec.mode_history()
            # Read-only without a login: the buttons are off.
            assert js(d, "return document.getElementById('cmd-stop').disabled") is True
            # Armed from another terminal: the swing-up starts with the page watching.
            rc, text = ctl(name, "arm", "--wait", "5")
            assert rc == 0 and "[ARM]" in text, text
            # The drawn angle against the truth, through the swing-up and into the balance:
            # the canvas's own reading now and then, and every sample the page drew (its log).
            drawn = []
            t_end = time.monotonic() + 8.0
            while time.monotonic() < t_end:
                drawn.append(read_drawn(d))
                time.sleep(0.2)
            log = js(d, "return window.pendulumStats.drawn")
            drawn += [(float(a), int(u)) for u, a in log]
            last = max(u for _, u in drawn)
            assert wait_for(lambda: watch.rec.truth[-1].utime > last + 10000, 3)
            drawn = [(a, u) for a, u in drawn if u >= watch.rec.truth[0].utime]
            errs = [abs(math.remainder(a - truth_angle_at(watch, u), 2 * math.pi))
                    for a, u in drawn]
            largest = max(abs(a) for a, _ in drawn)
            print(f"drawn angle against PENDULUM_TRUTH: {len(drawn)} readings, worst "
                  f"{math.degrees(max(errs)):.3f} deg, median {math.degrees(np.median(errs)):.3f} "
                  f"deg, largest |angle| {math.degrees(largest):.1f} deg")
            assert len({u for _, u in drawn}) >= 100, "the drawing did not follow the samples"
            assert math.degrees(max(errs)) < 2.0, max(errs)
            # The readings span the swing-up (large angles), not only the upright rod.
            assert math.degrees(largest) > 90, largest

            # The charts advance.
            end0 = float(js(d, "return document.getElementById('charts').dataset.chartEnd"))
            time.sleep(1.0)
            end1 = float(js(d, "return document.getElementById('charts').dataset.chartEnd"))
            points = int(js(d, "return document.getElementById('charts').dataset.chartPoints"))
            print(f"charts: end {end0:.3f} -> {end1:.3f} s in 1 s, {points} points in view")
            assert 0.5 < end1 - end0 < 1.5 and points > 500

            errors = b.console_errors()
            assert errors == [], errors
            # Forged commands are refused, and nothing reaches the bus.
            n_operator = watch.count("PENDULUM_OPERATOR")
            status = d.execute_async_script(
                "const done = arguments[0]; fetch('/api/command', {method: 'POST', headers: "
                "{'Content-Type': 'application/json'}, body: JSON.stringify({command: 'stop'})})"
                ".then(r => done(r.status));")
            assert status == 401, status
            # The one console error now is the forged request's own 401.
            errors = b.console_errors()
            assert len(errors) == 1 and "/api/command" in errors[0]["message"] and \
                "401" in errors[0]["message"], errors
            cookie = wt.login_cookie(url, demo_token(login_url))
            for kw, want in ((dict(origin="http://evil.example"), 403),
                             (dict(origin=None), 403),
                             (dict(origin=origin, host="evil.example:%s" % url.split(":")[2]
                                   .strip("/")), 403),
                             (dict(origin=origin, cookie=None), 401)):
                kw.setdefault("cookie", cookie)
                st, _, body = wt.http(url + "api/command", "POST", {"command": "stop"}, **kw)
                assert st == want, (kw, st, body)
            time.sleep(0.5)
            assert watch.count("PENDULUM_OPERATOR") == n_operator, "a refused command reached the bus"
            assert mode_now(watch) != "STOPPED"

            # The Foxglove server: advertise, subscribe, a message of the daemon's status.
            info_msg, channel, msg, ts = asyncio.run(wt.foxglove_flow(fox_port, "PENDULUM_CTRL"))
            schema = json.loads(channel["schema"])
            import jsonschema
            jsonschema.validate(msg, schema)
            assert channel["schemaEncoding"] == "jsonschema" and channel["encoding"] == "json"
            assert msg["mode_name"] in ("SWINGUP", "BALANCE"), msg["mode_name"]
            print(f"Foxglove: {info_msg['name']}, channel {channel['topic']} "
                  f"({channel['schemaName']}), a message in mode {msg['mode_name']}")

            # Logged in by the demo's login URL: STOP stops the daemon, its event on the page.
            assert wait_for(lambda: mode_now(watch) == "BALANCE", 10), watch.rec.mode_history()
            d.get(login_url)
            assert wait_for(lambda: js(d, "return document.getElementById('login-state')"
                                          ".textContent") == "logged in", 10)
            assert wait_for(lambda: js(d, "const b = document.getElementById('cmd-stop'); "
                                          "return b !== null && !b.disabled"), 10)
            time.sleep(2.0)   # the charts fill again after the reload
            d.save_screenshot(os.path.join(OUT, "web.png"))
            d.find_element("id", "cmd-stop").click()
            assert wait_for(lambda: mode_now(watch) == "STOPPED", 5), watch.rec.mode_history()
            assert watch.count("PENDULUM_OPERATOR") == n_operator + 1
            assert wait_for(lambda: "→ STOPPED" in page_events(d) and "STOP" in page_events(d), 5)
            assert wait_for(lambda: "the daemon answered" in js(
                d, "return document.getElementById('cmd-result').textContent"), 5)
            time.sleep(0.5)
            d.save_screenshot(os.path.join(OUT, "web-stopped.png"))

            # tools/ctl from another terminal: START and STOP of the same run.
            rc, text = ctl(name, "start", "--wait", "5")
            assert rc == 0 and "STOPPED ->" in text, text
            rc, text = ctl(name, "stop", "--wait", "5")
            assert rc == 0 and "-> STOPPED" in text, text
            assert wait_for(lambda: mode_now(watch) == "STOPPED", 5)
            assert wait_for(lambda: page_events(d).count("→ STOPPED") >= 2, 5)
            errors = b.console_errors()
            assert errors == [], errors
    finally:
        watch.close()

    assert demo.wait(DURATION + 90) in (0, 1), demo.output()
    out = demo.output()
    print(out[-1500:])
    assert "[demo] mcap" in out
    # The run's namespace and registration went with it.
    assert netns not in subprocess.run(["ip", "netns", "list"], capture_output=True,
                                       text=True).stdout
    assert name not in [i["run"] for i in demo_join.running()]
    check_mcap(os.path.join(OUT, "run.lcmlog"), os.path.join(OUT, "run.mcap"))


def demo_token(login_url):
    return login_url.split("token=", 1)[1]


def check_mcap(log_path, mcap_path):
    """Every message of the LCM log in the MCAP file, per channel, each JSON one valid under its
    schema, every schema valid JSON Schema."""
    import jsonschema
    import lcm
    from mcap.reader import make_reader
    want = {}
    log = lcm.EventLog(log_path, "r")
    for ev in log:
        want[ev.channel] = want.get(ev.channel, 0) + 1
    log.close()
    got, validators = {}, {}
    with open(mcap_path, "rb") as fh:
        r = make_reader(fh)
        for schema, channel, message in r.iter_messages():
            got[channel.topic] = got.get(channel.topic, 0) + 1
            if schema is None:
                assert channel.message_encoding == "lcm", channel
                continue
            v = validators.get(schema.id)
            if v is None:
                s = json.loads(schema.data)
                jsonschema.Draft202012Validator.check_schema(s)
                v = validators[schema.id] = jsonschema.Draft202012Validator(s)
            v.validate(json.loads(message.data))
    print(f"MCAP: {sum(got.values())} messages on {len(got)} channels "
          f"({len(validators)} schemas), the log: {sum(want.values())}")
    assert got == want
    assert {"PENDULUM_Q8", "PENDULUM_CTRL", "PENDULUM_FORCE", "PENDULUM_EVENT",
            "PENDULUM_OPERATOR", "PENDULUM_TRUTH"} <= set(got)
