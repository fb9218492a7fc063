"""pendulum-web: the live web view and operator console of a pendulum rig, and its Foxglove
WebSocket server. An ordinary LCM subscriber of its own process (docs/web.md)."""
