"""A client of the published Foxglove WebSocket protocol written from its specification
(foxglove/ws-protocol's docs/spec.md), offering only `foxglove.websocket.v1`, against
`xneck run --live`: it subscribes to every advertised channel and decodes every binary message
frame (opcode 1: subscription id u32, log time u64, little endian, then the payload) until the
server closes; each channel must carry messages, each a JSON object whose keys its advertised
JSON schema lists, its log time its `sim_time_s`.

usage: live_client.py ws://HOST:PORT
"""
import json
import struct
import sys

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

PROTOCOL = "foxglove.websocket.v1"


def main(url):
    channels = {}  # subscription id -> [channel, schema properties, count]
    server = None
    with connect(url, subprotocols=[PROTOCOL], max_size=None) as ws:
        if ws.subprotocol != PROTOCOL:
            raise AssertionError(f"the server answered subprotocol {ws.subprotocol!r}")
        try:
            for frame in ws:
                if isinstance(frame, str):
                    message = json.loads(frame)
                    if message["op"] == "serverInfo":
                        server = message["name"]
                    elif message["op"] == "advertise":
                        subscriptions = []
                        for channel in message["channels"]:
                            if (channel["encoding"], channel["schemaEncoding"]) != ("json", "jsonschema"):
                                raise AssertionError(f"{channel['topic']}: {channel['encoding']}")
                            properties = set(json.loads(channel["schema"]).get("properties", {}))
                            sid = len(channels)
                            channels[sid] = [channel, properties, 0]
                            subscriptions.append({"id": sid, "channelId": channel["id"]})
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))
                    continue
                if frame[0] != 0x01:
                    continue  # other binary frames (time, service responses) carry no channel
                sid, log_time = struct.unpack_from("<IQ", frame, 1)
                entry = channels[sid]
                topic = entry[0]["topic"]
                payload = json.loads(frame[13:])
                unknown = set(payload) - entry[1]
                if unknown:
                    raise AssertionError(f"{topic}: keys {sorted(unknown)} not in its schema")
                if abs(log_time - payload["sim_time_s"] * 1e9) > 1:
                    raise AssertionError(f"{topic}: log time {log_time} ns, sim_time_s {payload['sim_time_s']}")
                entry[2] += 1
        except ConnectionClosed:
            pass
    if server is None or not channels:
        raise AssertionError(f"serverInfo {server!r}, {len(channels)} channels advertised")
    for channel, _, count in channels.values():
        if count == 0:
            raise AssertionError(f"{channel['topic']}: no message")
    counts = ", ".join(f"{c['topic']} {n}" for c, _, n in channels.values())
    print(f"Python client ({PROTOCOL}), server {server}: {counts}")


if __name__ == "__main__":
    main(sys.argv[1])
