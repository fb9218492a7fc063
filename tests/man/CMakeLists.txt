# The man pages of build/man: groff's warnings, the options of each --help, every key of each
# table with its default (the package's test checks them as installed).
pendulum_add_pytest(man_pages FILE tests/man/test_man_pages.py LABELS unit TIMEOUT 120)
