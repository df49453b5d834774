"""Policy serving: `Policy` (training transforms + jitted sampling) and an openpi-protocol websocket server."""
