"""A rogue outside the run (the official iceoryx2 binding): every 5 ms, a fresh node
(whose creation removes dead nodes' resources), then robot ID's frame subscriber and
action publisher of every life it finds, newest first; it answers what it reads and sends
an action of its own on every publisher it holds. Ends when STOP exists.
Usage: rogue_lives.py PREFIX ID LOG STOP"""
import ctypes, glob, os, re, struct, sys, time
import iceoryx2 as iox

prefix, rid, stop = sys.argv[1], int(sys.argv[2]), sys.argv[4]
log = open(sys.argv[3], "a", buffering=1)
ROOT = "/dev/shm/iceoryx2-swarm/"

def services():
    """{(kind, life): payload size} of robot RID's services of the run."""
    found = {}
    for f in glob.glob(ROOT + "services/" + prefix + "*.service"):
        try:
            t = open(f).read()
            m = re.search(r'service_name = "(frame|action)/%d/(\d+)"' % rid, t)
            if m:
                size = t.split("[messaging_pattern.PublishSubscribe.message_type_details.payload]")[1]
                found[(m.group(1), int(m.group(2)))] = int(size.split("size = ")[1].split()[0])
        except (OSError, IndexError, ValueError):
            pass
    return found

def blob(tn, n):
    class B(ctypes.Structure):
        _fields_ = [("raw", ctypes.c_uint64 * (n // 8))]
        @staticmethod
        def type_name():
            return tn
    return B

iox.set_log_level_from_env_or(iox.LogLevel.Fatal)
cfg = iox.config.default()
cfg.global_cfg.root_path = iox.Path.new(ROOT)
cfg.global_cfg.prefix = iox.FileName.new(prefix)
subs, pubs, nodes = {}, {}, []
while not os.path.exists(stop):
    try:
        node = iox.NodeBuilder.new().config(cfg).create(iox.ServiceType.Ipc)
        nodes = nodes[-50:] + [node]
        for (kind, life), size in sorted(services().items(), key=lambda kv: -kv[0][1]):
            if (kind == "frame" and life in subs) or (kind == "action" and life in pubs):
                continue
            try:
                name = iox.ServiceName.new(f"{kind}/{rid}/{life}")
                if kind == "frame":
                    svc = node.service_builder(name).publish_subscribe(blob("swarm::Frame", size)).open()
                    subs[life] = svc.subscriber_builder().create()
                    log.write(f"{time.time():.3f} got frame/{rid}/{life} subscriber\n")
                else:
                    svc = node.service_builder(name).publish_subscribe(blob("swarm::Action", size)).open()
                    pubs[life] = (svc.publisher_builder().create(), size)
                    log.write(f"{time.time():.3f} got action/{rid}/{life} publisher\n")
            except Exception:
                pass
    except Exception:
        pass
    tick = 0
    for life, sub in list(subs.items()):
        try:
            while True:
                s = sub.receive()
                if s is None:
                    break
                raw = bytes(ctypes.string_at(ctypes.addressof(s.payload().contents), 32))
                tick, _, robot, _, _ = struct.unpack("<QQIId", raw)
                log.write(f"{time.time():.3f} read frame of robot {robot} tick {tick} life {life}\n")
        except Exception as e:
            log.write(f"error {e}\n")
            del subs[life]
    for life, (pub, size) in list(pubs.items()):
        try:
            a = bytearray(size)
            struct.pack_into("<QQQIBBxxd", a, 0, tick, 0, 0, rid, 0, 1, 1.0)
            sample = pub.loan_uninit()
            ctypes.memmove(ctypes.addressof(sample.payload().contents), bytes(a), size)
            sample.assume_init().send()
            log.write(f"{time.time():.3f} sent action life {life}\n")
        except Exception as e:
            log.write(f"error {e}\n")
            del pubs[life]
    time.sleep(0.005)
log.write("rogue done\n")
