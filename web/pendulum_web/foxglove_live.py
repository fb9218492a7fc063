"""The live bus for Foxglove: the Foxglove WebSocket protocol served by the `foxglove-sdk` package
(its server, its framing, its per-client bounded queue), one channel per LCM channel, named as
the LCM channel is (as in tools/lcm2mcap's MCAP files, so that one layout opens both), JSON
with the type's JSON Schema. A message is converted only while some client subscribes to its
channel."""
import json

import foxglove

import lcm_json


class FoxgloveBridge:
    def __init__(self, host, port, backlog, schemas):
        self.schemas = schemas
        self.ctx = foxglove.Context()
        self.server = foxglove.start_server(name="pendulum", host=host, port=port,
                                            context=self.ctx, message_backlog_size=backlog)
        self.channels = {}
        self.unknown = 0
        self.logged = 0

    @property
    def port(self):
        return self.server.port

    def _channel(self, name, data):
        cls = lcm_json.type_of(data)
        if cls is None:
            return None
        tname = lcm_json.full_name(cls)
        schema = foxglove.Schema(name=tname, encoding="jsonschema",
                                 data=json.dumps(self.schemas[tname]).encode())
        return foxglove.Channel(name, schema=schema, message_encoding="json", context=self.ctx,
                                metadata={"lcm_type": tname,
                                          "lcm_fingerprint": cls._get_packed_fingerprint().hex()})

    def on_message(self, channel, data, arrival):
        ch = self.channels.get(channel)
        if ch is None:
            # A channel of an unknown type is not advertised (and counted once).
            ch = self.channels[channel] = self._channel(channel, data) or False
            if ch is False:
                self.unknown += 1
        if not ch or not ch.has_sinks():
            return
        cls, obj = lcm_json.decode(data)
        if obj is None:
            return
        ch.log(json.dumps(obj, separators=(",", ":")).encode(), log_time=int(arrival * 1e9))
        self.logged += 1

    def close(self):
        self.server.stop()
