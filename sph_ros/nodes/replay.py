"""`replay <bag>`: republish a recorded bag into the ROS graph with its original timing and QoS, or
`replay <bag> --resimulate` to run the recorded inputs through a fresh simulation.

Playing: every selected topic gets a publisher of the type its MCAP schema names (`pkg/msg/Type`,
schema encoding `ros2msg`, message encoding `cdr`) and the QoS its publishers offered when it was
recorded (`offered_qos_profiles`; rosbag2's rule: when all recorded offers agree on reliability,
durability, deadline and liveliness, that profile, else the default profile; recorded history/depth
"unknown"/0 becomes keep-last 10). The recorded bytes are published as they are (raw), at their log
(receive) times: message k goes out `(log_time[k] - log_time[first]) / rate` after the start.
A topic whose type is not installed, whose encodings are not ros2msg/cdr, or whose first message
does not deserialise as the installed type is named and skipped; the others play.

Bags: a bag directory (rosbag2 layout, any storage split into several .mcap files) or a bare .mcap
file, written by sim_node or by any rosbag2/MCAP ros2-profile writer. A bag that was not closed
(no summary) is read sequentially. A truncated or corrupt bag plays every message that can be read
(damaged chunks and records are skipped, reading goes on after them); each damaged part is named
once (file, byte offset, what is wrong: `replay: stopped: ...` where reading ended, `replay:
skipped: ...` where it went on), and replay exits with status 1.

Exit status: 0 played to the end; 1 stopped early (damaged bag); 2 bad arguments, the bag cannot be
opened, or nothing in it can be played; 130 interrupted (Ctrl-C).
"""
import argparse
import sys
import threading
import time

from ..io import msgdefs
from ..io.bag import BagError, BagReader, BagReadError

NODE_NAME = "replay"
WAIT_FOR_SUBSCRIBERS_TIMEOUT_S = 30.0
ACK_TIMEOUT_S = 2.0


def _topic_name(name):
    return name if name.startswith("/") else "/" + name


def parse_arguments(argv):
    parser = argparse.ArgumentParser(
        prog="replay", description="Republish a recorded bag (rosbag2 MCAP) with its timing and "
        "QoS, or re-simulate its recorded inputs (--resimulate).",
        epilog="ROS arguments go after --ros-args, e.g. --ros-args -r __ns:=/sim2.")
    parser.add_argument("bag", help="bag directory (metadata.yaml + .mcap) or an .mcap file")
    parser.add_argument("--rate", type=float, default=1.0,
                        help="playback speed factor (default 1; 0: as fast as possible)")
    parser.add_argument("--loop", action="store_true", help="play again and again until Ctrl-C")
    parser.add_argument("--start", type=float, default=0.0, metavar="S",
                        help="start this many seconds after the bag's first message")
    parser.add_argument("--end", type=float, default=None, metavar="S",
                        help="stop at this many seconds after the bag's first message")
    parser.add_argument("--topics", nargs="+", default=None, metavar="TOPIC",
                        help="play only these topics")
    parser.add_argument("--remap", action="append", default=[], metavar="OLD:=NEW",
                        help="publish topic OLD as NEW (repeatable)")
    parser.add_argument("--delay", type=float, default=0.0, metavar="S",
                        help="wait this long after creating the publishers before playing")
    parser.add_argument("--wait-for-subscribers", action="store_true",
                        help="before playing, wait (up to 30 s) until every publisher has a "
                        "subscriber")
    parser.add_argument("--quiet", action="store_true", help="print only problems and the summary")
    resim = parser.add_argument_group("re-simulation (bags recorded by sim_node)")
    resim.add_argument("--resimulate", action="store_true",
                       help="rebuild the recorded scene, feed it the recorded inputs at their "
                       "simulated times and compare with the recorded particles frame by frame")
    resim.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override a scene key for the re-simulation (repeatable), e.g. "
                       "particle_spacing=0.015, time_step=0.00025")
    resim.add_argument("--output", metavar="BAG", default=None,
                       help="write the re-simulated run as a new bag")
    resim.add_argument("--tolerance", type=float, default=None, metavar="M",
                       help="exit 3 if any frame's maximum position difference exceeds M metres")
    resim.add_argument("--max-frames", type=int, default=None, metavar="N",
                       help="stop after comparing N frames")
    arguments = parser.parse_args(argv)
    if arguments.rate < 0:
        parser.error(f"--rate {arguments.rate:g}: must be >= 0 (0: as fast as possible)")
    if arguments.start < 0:
        parser.error(f"--start {arguments.start:g}: must be >= 0 s")
    if arguments.end is not None and arguments.end < arguments.start:
        parser.error(f"--end {arguments.end:g} is before --start {arguments.start:g}")
    remaps = {}
    for item in arguments.remap:
        old, sep, new = item.partition(":=")
        if not sep or not old or not new:
            parser.error(f"--remap {item!r}: expected OLD:=NEW")
        remaps[_topic_name(old)] = _topic_name(new)
    arguments.remaps = remaps
    if arguments.topics is not None:
        arguments.topics = [_topic_name(t) for t in arguments.topics]
    return arguments


def choose_qos(profiles):
    """rosbag2's `adapt_offer_to_recorded_offers`: the recorded offer when all agree on the
    policies that decide compatibility, else the default profile; (QoSProfile, note or None)."""
    from rclpy.qos import QoSProfile

    if not profiles:
        return QoSProfile(depth=10), "no recorded QoS: default profile (reliable, volatile)"
    keys = ("reliability", "durability", "deadline", "liveliness", "liveliness_lease_duration")
    first = profiles[0]
    if any(any(p.get(k) != first.get(k) for k in keys) for p in profiles[1:]):
        return QoSProfile(depth=10), "recorded publishers offered different QoS: default profile"
    mapping = dict(first)
    if mapping.get("history") in (None, "unknown", "system_default", 0, 3) or \
            not mapping.get("depth"):
        mapping["history"], mapping["depth"] = "keep_last", 10
    return msgdefs.qos_from_dict(mapping), None


class Player:
    """Publishers for the playable topics of `reader`, and the timed playback loop."""

    def __init__(self, node, reader, arguments, out=sys.stdout, err=sys.stderr):
        self.node = node
        self.reader = reader
        self.arguments = arguments
        self.out = out
        self.err = err
        self.publishers = {}      # recorded topic -> (publisher, class, output topic)
        self.skipped = {}         # recorded topic -> reason
        self.checked = set()
        self.counts = {}
        self.bytes = 0
        self.pass_played = 0

    def say(self, text):
        if not self.arguments.quiet:
            print(text, file=self.out, flush=True)

    def warn(self, text):
        print(f"replay: {text}", file=self.err, flush=True)

    def prepare(self):
        topics = self.reader.topics()
        selected = self.arguments.topics or sorted(topics)
        for name in selected:
            if name not in topics:
                self.skipped[name] = f"not in the bag (topics: {', '.join(sorted(topics))})"
                continue
            info = topics[name]
            if info.message_encoding != "cdr":
                self.skipped[name] = f"message encoding {info.message_encoding!r} is not cdr"
                continue
            if info.schema_encoding != "ros2msg":
                self.skipped[name] = (f"schema encoding {info.schema_encoding!r} is not ros2msg"
                                      f" (type {info.type or 'unknown'})")
                continue
            try:
                cls = msgdefs.message_class(info.type)
            except (LookupError, ValueError) as error:
                self.skipped[name] = f"cannot decode: {error}"
                continue
            try:
                installed = msgdefs.full_text(info.type)
                if installed.strip() != info.schema_text.strip():
                    self.say(f"note: {name}: the recorded definition of {info.type} differs from "
                             "the installed one; its messages are checked against the installed "
                             "type")
            except LookupError:
                pass
            qos, note = choose_qos(info.qos_profiles)
            if note:
                self.say(f"note: {name}: {note}")
            output = self.arguments.remaps.get(name, name)
            publisher = self.node.create_publisher(cls, output, qos)
            self.publishers[name] = (publisher, cls, output)
            self.counts[name] = 0
        for name, reason in self.skipped.items():
            self.warn(f"skipping topic {name}: {reason}")
        return bool(self.publishers)

    def wait_for_subscribers(self, timeout=WAIT_FOR_SUBSCRIBERS_TIMEOUT_S):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            waiting = [output for publisher, _, output in self.publishers.values()
                       if publisher.get_subscription_count() == 0]
            if not waiting:
                return True
            time.sleep(0.05)
        self.warn(f"no subscriber after {timeout:g} s on: {', '.join(waiting)}; playing anyway")
        return False

    def wait_for_acks(self, timeout=ACK_TIMEOUT_S):
        """Before exiting: give reliable subscribers up to `timeout` s to acknowledge what was
        published last (a process that exits at once can take undelivered samples with it)."""
        from rclpy.duration import Duration

        deadline = time.monotonic() + timeout
        for publisher, _, _ in self.publishers.values():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            try:
                publisher.wait_for_all_acked(Duration(nanoseconds=int(remaining * 1e9)))
            except Exception:
                pass

    def _publishable(self, message):
        entry = self.publishers.get(message.topic)
        if entry is None:
            return None
        if message.topic not in self.checked:
            from rclpy.serialization import deserialize_message
            self.checked.add(message.topic)
            try:
                deserialize_message(message.data, entry[1])
            except Exception as error:
                reason = (f"its first message does not deserialise as the installed "
                          f"{message.type} ({type(error).__name__}: {error})")
                self.warn(f"skipping topic {message.topic}: {reason}")
                self.skipped[message.topic] = reason
                self.node.destroy_publisher(entry[0])
                del self.publishers[message.topic]
                return None
        return entry[0]

    def play_once(self, stop):
        """One pass over the selected range: (messages played, BagReadError naming the damaged
        parts skipped, or None)."""
        self.pass_played = 0
        try:
            self._play_range(stop)
        except BagReadError as error:
            return self.pass_played, error
        return self.pass_played, None

    def _play_range(self, stop):
        first, _ = self.reader.time_range()
        if first is None:
            return
        start_ns = first + int(round(self.arguments.start * 1e9))
        end_ns = (None if self.arguments.end is None
                  else first + int(round(self.arguments.end * 1e9)))
        rate = self.arguments.rate
        t0_bag = None
        t0_wall = None
        for message in self.reader.messages(topics=list(self.publishers), start_ns=start_ns,
                                            end_ns=end_ns):
            if stop.is_set():
                break
            publisher = self._publishable(message)
            if publisher is None:
                continue
            if t0_bag is None:
                t0_bag, t0_wall = message.log_time, time.monotonic()
            if rate > 0:
                target = t0_wall + (message.log_time - t0_bag) / 1e9 / rate
                while not stop.is_set():
                    remaining = target - time.monotonic()
                    if remaining <= 0:
                        break
                    stop.wait(min(remaining, 0.1))
                if stop.is_set():
                    break
            publisher.publish(bytes(message.data))
            self.counts[message.topic] += 1
            self.bytes += len(message.data)
            self.pass_played += 1


def play(arguments, out=sys.stdout, err=sys.stderr, ros_args=None):
    from .ros_session import ros_initialised

    try:
        reader = BagReader(arguments.bag)
    except BagError as error:
        print(f"replay: {error}", file=err, flush=True)
        return 2
    for problem in reader.problems():
        print(f"replay: note: {problem}; reading it sequentially", file=err, flush=True)
    # The node only publishes (discovery and matching run in the middleware's own threads), so it
    # is never spun: nothing can hold the playback loop.
    with ros_initialised(ros_args):
        return _play(reader, arguments, out, err)


def _play(reader, arguments, out, err):
    """The playback of `play`, with rclpy initialised: the exit code."""
    import rclpy

    from .ros_session import SHUTDOWN_ERRORS, is_shutdown_signal

    node = rclpy.create_node(NODE_NAME)
    stop = threading.Event()
    player = Player(node, reader, arguments, out, err)
    code = 0
    started = time.monotonic()
    try:
        if not player.prepare():
            print("replay: nothing to play", file=err, flush=True)
            return 2
        if arguments.wait_for_subscribers:
            player.wait_for_subscribers()
        if arguments.delay > 0:
            time.sleep(arguments.delay)
        player.say(f"playing {reader.path} ({len(player.publishers)} topics) at rate "
                   f"{arguments.rate:g}{', looping' if arguments.loop else ''}")
        started = time.monotonic()
        reported = set()
        while rclpy.ok():
            played, damaged = player.play_once(stop)
            if damaged is not None:
                code = 1
                fresh = [d for d in damaged.damage if d not in reported]
                reported.update(fresh)
                for damage in fresh:
                    kind = "stopped" if damage.what == "stopped" else "skipped"
                    print(f"replay: {kind}: {damage}", file=err, flush=True)
                if fresh:
                    print(f"replay: damaged bag: {len(reported)} damaged parts; the "
                          f"{played} readable messages of this pass were played", file=err,
                          flush=True)
            if not arguments.loop or played == 0 or stop.is_set():
                break
    except SHUTDOWN_ERRORS as error:
        if not is_shutdown_signal(error):
            raise
        stop.set()
        code = 130
    finally:
        elapsed = time.monotonic() - started
        total = sum(player.counts.values())
        rate_text = (f", {total / elapsed:.0f} msg/s, {player.bytes / elapsed / 1e6:.1f} MB/s"
                     if elapsed > 0 and total else "")
        print(f"replay: played {total} messages ({player.bytes / 1e6:.1f} MB) in {elapsed:.2f} s"
              f"{rate_text}", file=out, flush=True)
        if not arguments.quiet:
            for name, count in sorted(player.counts.items()):
                output = player.publishers.get(name, (None, None, name))[2]
                print(f"  {name}{' -> ' + output if output != name else ''}: {count}", file=out,
                      flush=True)
        player.wait_for_acks()
        reader.close()
        node.destroy_node()
    return code


def split_ros_args(argv):
    """(own arguments, ROS arguments): every `--ros-args ... [--]` block goes to ROS. (rclpy's
    remove_ros_args would also take our `--remap OLD:=NEW` values for old-style remap rules.)"""
    own, ros = [], []
    inside = False
    for item in argv:
        if item == "--ros-args":
            inside = True
            ros.append(item)
        elif inside and item == "--":
            inside = False
            ros.append(item)
        elif inside:
            ros.append(item)
        else:
            own.append(item)
    return own, ros


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    own, ros = split_ros_args(argv)
    arguments = parse_arguments(own)
    if arguments.resimulate:
        from .resimulate import resimulate
        return resimulate(arguments)
    return play(arguments, ros_args=["replay"] + ros)


if __name__ == "__main__":
    sys.exit(main())
