# Talks to a (virtual) Feetech bus through Feetech's own Python SDK (`feetech-servo-sdk`,
# module scservo_sdk), as LeRobot does. Input on stdin (JSON):
#   {"port": PATH, "ping": [ids], "read": [[id, addr, size]], "write": [[id, addr, size, value]],
#    "reg_write": [id, addr, [bytes]], "sync_write": {"addr", "len", "values": [[id, value]]},
#    "sync_read": {"addr", "len", "ids"}}
# Output (JSON): {"ping": [[id, model]], "read": [values], "sync_read": [[id, value]]}
import json
import sys

import scservo_sdk as sdk

# The SDK waits for a reply twice its 16 ms latency timer and never retries: a loaded 2-core
# machine can stall the emulator's thread for longer. The wait changes nothing checked.
sdk.port_handler.LATENCY_TIMER = 250

req = json.load(sys.stdin)
port = sdk.PortHandler(req["port"])
if not port.openPort() or not port.setBaudRate(1000000):
    sys.exit("cannot open " + req["port"])
ph = sdk.PacketHandler(0)  # 0: little-endian words (STS series)


def check(result, error, what):
    if result != sdk.COMM_SUCCESS:
        sys.exit("%s: %s" % (what, ph.getTxRxResult(result)))
    if error != 0:
        sys.exit("%s: servo error %s" % (what, ph.getRxPacketError(error)))


out = {"ping": [], "read": [], "sync_read": []}
for i in req["ping"]:
    model, result, error = ph.ping(port, i)
    check(result, error, "ping %d" % i)
    out["ping"].append([i, model])

for i, addr, size in req["read"]:
    if size == 1:
        value, result, error = ph.read1ByteTxRx(port, i, addr)
    else:
        value, result, error = ph.read2ByteTxRx(port, i, addr)
    check(result, error, "read %d@%d" % (i, addr))
    out["read"].append(value)

for i, addr, size, value in req["write"]:
    if size == 1:
        result, error = ph.write1ByteTxRx(port, i, addr, value)
    else:
        result, error = ph.write2ByteTxRx(port, i, addr, value)
    check(result, error, "write %d@%d" % (i, addr))

if req.get("reg_write"):
    i, addr, data = req["reg_write"]
    result, error = ph.regWriteTxRx(port, i, addr, len(data), data)
    check(result, error, "reg_write %d@%d" % (i, addr))
    ph.action(port, sdk.BROADCAST_ID)

sw = req["sync_write"]
group = sdk.GroupSyncWrite(port, ph, sw["addr"], sw["len"])
for i, value in sw["values"]:
    data = [value & 0xFF, (value >> 8) & 0xFF][: sw["len"]]
    if not group.addParam(i, data):
        sys.exit("sync write addParam %d failed" % i)
result = group.txPacket()
check(result, 0, "sync write")

sr = req["sync_read"]
group = sdk.GroupSyncRead(port, ph, sr["addr"], sr["len"])
for i in sr["ids"]:
    if not group.addParam(i):
        sys.exit("sync read addParam %d failed" % i)
result = group.txRxPacket()
check(result, 0, "sync read")
for i in sr["ids"]:
    if not group.isAvailable(i, sr["addr"], sr["len"]):
        sys.exit("sync read: no data from %d" % i)
    out["sync_read"].append([i, group.getData(i, sr["addr"], sr["len"])])

port.closePort()
print(json.dumps(out))
