#!/usr/bin/env python3
"""A small Foxglove WebSocket client (protocol v1) over the `websockets` package: connects to
ADDR, waits for the channels TOPIC... to be advertised, subscribes to them and decodes messages
(opcode 1: subscription id u32, log time u64, then the payload; JSON on these channels) until it
has COUNT of each or TIMEOUT seconds pass. Prints JSON: per topic, the schema name, the number
of messages decoded and the last one. Used by tests/tests/foxglove_live.rs."""
import asyncio
import json
import struct
import sys

import websockets


async def main(addr, count, timeout, topics):
    out = {"topics": {}, "server": None}
    async with websockets.connect(f"ws://{addr}", subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"],
                                  max_size=None) as ws:
        subs = {}
        loop = asyncio.get_running_loop()
        end = loop.time() + timeout
        while loop.time() < end:
            try:
                msg = await asyncio.wait_for(ws.recv(), timeout=max(0.1, end - loop.time()))
            except asyncio.TimeoutError:
                break
            if isinstance(msg, str):
                m = json.loads(msg)
                if m.get("op") == "serverInfo":
                    out["server"] = m.get("name")
                elif m.get("op") == "advertise":
                    wanted = []
                    for ch in m["channels"]:
                        if ch["topic"] in topics and ch["topic"] not in [s["topic"] for s in subs.values()]:
                            sid = len(subs) + 1
                            subs[sid] = {"topic": ch["topic"], "schema": ch.get("schemaName")}
                            out["topics"][ch["topic"]] = {"schema": ch.get("schemaName"),
                                                          "encoding": ch.get("encoding"), "messages": 0}
                            wanted.append({"id": sid, "channelId": ch["id"]})
                    if wanted:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": wanted}))
            else:
                if msg[0] != 1:
                    continue
                sid, log_time = struct.unpack_from("<IQ", msg, 1)
                if sid not in subs:
                    continue
                t = out["topics"][subs[sid]["topic"]]
                t["last"] = json.loads(msg[13:])
                t["log_time"] = log_time
                t["messages"] += 1
                if len(out["topics"]) == len(topics) and all(v["messages"] >= count for v in out["topics"].values()):
                    break
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    asyncio.run(main(sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), sys.argv[4:]))
