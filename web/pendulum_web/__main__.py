import sys

from pendulum_web.main import main

sys.exit(main(sys.argv[1:]))
