# pendulum-pair: one lockstep run of pendulumd and pendulum-sim in a network namespace of its
# own, for tools/campaign (tools/lib/campaign_run.py). Not installed: a tool of the checkout.
add_executable(pendulum-pair pair.c)
