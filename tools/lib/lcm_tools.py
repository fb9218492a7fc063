"""LCM's own programs (lcm-logger, lcm-logplayer) as child processes that can be stopped.

The venv's bin/lcm-logger is a Python entry point that runs the real program as a child of its
own: a signal to it ends the wrapper and leaves the program running (a logger that goes on
writing into the run's log, or into a log being replayed, for ever). These run the real
programs from the lcm package's bin/ folder, so that the PID is the program's.
"""
import os
import shutil
import subprocess
import time

import lcm

# Below the daemon's loop (50 by default) and above every process that is not real time.
LOGGER_PRIORITY = 20


def lcm_tool(name):
    """Path of one of LCM's programs shipped with the Python package (lcm==1.5.3)."""
    path = os.path.normpath(os.path.join(os.path.dirname(lcm.__file__), "..", "bin", name))
    if not os.access(path, os.X_OK):
        raise FileNotFoundError(f"{name} is not in the lcm package ({path})")
    return path


def start_logger(url, log):
    """lcm-logger on `url` into `log`. liblcm queues 30 messages per subscription and the logger
    does not raise that: a lockstep run sends thousands a second, and a logger that the host
    does not schedule for 10 ms drops them. SCHED_FIFO (as root) keeps the record whole."""
    args = [lcm_tool("lcm-logger"), "--lcm-url=" + url, "--quiet", "--force", log]
    if os.geteuid() == 0 and shutil.which("chrt"):
        args = ["chrt", "-f", str(LOGGER_PRIORITY)] + args
    return subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def stop_logger(logger):
    """After the last messages are in (0.3 s), SIGTERM, then SIGKILL after 5 s."""
    time.sleep(0.3)
    logger.terminate()
    try:
        logger.wait(timeout=5)
    except subprocess.TimeoutExpired:
        logger.kill()
        logger.wait()
