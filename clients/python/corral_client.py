"""A corral operator client in Python, over Zenoh (the `eclipse-zenoh` package from PyPI).

It speaks the protocol of docs/protocol.md with the codec of `corral_wire.py` (the byte layout
and the MACs, which need the PyPI package `blake3`) and Zenoh for transport: it joins through
the coordinator with an operator id and token, keeps the session's capability from the
`JoinReply` to itself, holds the operator's liveliness token, subscribes to its session's
observations and events, starts episodes and sends actions. Every action and control is MAC'd
with the capability and numbered from 1 in each session (section 5 of the protocol).

As a library:

    from corral_client import CorralClient, policy_for

    with CorralClient("tcp/127.0.0.1:7447", "alice", "alice-token") as client:
        assignment = client.join()                    # the task, action space, rate ...
        policy = policy_for(assignment)
        for _ in range(3):
            client.start_episode()
            for obs in client.observations():         # one per worker step, until the end
                client.send_action(policy(obs))
            print(client.last_episode)                # {"episode_id", "outcome", "steps"}
        client.end_session()

As a program, it joins, drives `--episodes N` episodes with a simple scripted policy for the
assigned task (energy swing-up and balance for the pendulum, state feedback for the cart-pole,
holding still for anything else) and prints one line per episode:

    python3 clients/python/corral_client.py --connect tcp/127.0.0.1:7447 \\
        --operator alice --token alice-token --episodes 2

The exit status is 0 when every episode was recorded, 1 on a protocol or connection error,
2 when the coordinator refused the operator or has no work.

After a crash or restart the old session cannot be resumed (its capability was only in the
old process's memory): the client joins again, the coordinator answers "closing your previous
session ...; retry" (`NoWork`, retry) and has the worker close the old session, and a retry
moments later gets a new session (docs/protocol.md section 5.7).
"""

import argparse
import collections
import json
import math
import pathlib
import sys
import threading
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

import corral_wire as cw  # noqa: E402

# Key expressions of docs/protocol.md section 1.
def key_join(operator_id):
    # Each operator joins on its own key: over TLS the router lets an operator's certificate
    # ask only its own, so a token is good only with its operator's certificate.
    return f"corral/v1/coordinator/join/{operator_id}"



def key_action(operator_id, session_id):
    return f"corral/v1/session/{operator_id}/{session_id}/action"


def key_obs(operator_id, session_id):
    return f"corral/v1/session/{operator_id}/{session_id}/obs"


def key_event(operator_id, session_id):
    return f"corral/v1/session/{operator_id}/{session_id}/event"


def key_control(operator_id, session_id):
    return f"corral/v1/session/{operator_id}/{session_id}/control"


def key_alive_operator(operator_id):
    return f"corral/v1/alive/operator/{operator_id}"


#: In lockstep the worker re-sends its last observation when no action arrived for a while;
#: an observation of a step already answered more recently than this is a duplicate that
#: crossed our action in flight, and is not handed out again.
RESEND_AFTER_S = 0.2


class CorralError(RuntimeError):
    """A protocol or connection failure: no reply, an unexpected reply, a refused command."""


class JoinRefused(CorralError):
    """The coordinator refused the operator (unknown operator, wrong token, limits)."""


class NoWork(CorralError):
    """The coordinator has no work for this operator, and says none will come."""


class SessionClosed(CorralError):
    """The session was closed by the worker (episode or time limit, or our EndSession)."""


class CommandRefused(CorralError):
    """The worker refused a session control command; `reason` says why."""

    def __init__(self, command, reason):
        super().__init__(f"{command} refused: {reason}")
        self.command = command
        self.reason = reason


#: The worker's answer to EndEpisode (or Discard) when no episode runs: the episode ended itself
#: (success, failure, step limit) while the command was on its way (docs/protocol.md §1).
NO_EPISODE_RUNNING = "no episode is running"


def _zenoh():
    try:
        import zenoh
    except ImportError as e:
        raise CorralError(
            "the `zenoh` module is missing: pip install eclipse-zenoh==1.10.2"
        ) from e
    return zenoh


class CorralClient:
    """One operator's connection: join, episodes, actions.

    `connect` is a Zenoh endpoint list (or one endpoint), e.g. "tcp/127.0.0.1:7447": the
    corral router. Observations are latest-wins (a slow consumer sees the newest); events are
    queued and never dropped. Not thread-safe: use one client from one thread.

    The session's capability (the key of every MAC) stays inside the client: `assignment` is
    the Assignment without it.
    """

    def __init__(
        self,
        connect,
        operator_id,
        token,
        *,
        client="python",
        reply_timeout=10.0,
        join_timeout=60.0,
        zenoh_config=None,
    ):
        self.operator_id = operator_id
        self.token = token
        self.client = client
        self.reply_timeout = float(reply_timeout)
        self.join_timeout = float(join_timeout)
        self.connect = [connect] if isinstance(connect, str) else list(connect)
        self.zenoh_config = zenoh_config
        #: The current `Assignment` (dict, without its secret `capability`), once joined.
        self.assignment = None
        #: The running episode's `EpisodeStarted` fields, while one runs.
        self.episode = None
        #: `{"episode_id", "outcome", "steps"}` of the last episode that ended.
        self.last_episode = None
        #: The last observation received (the final one of an episode included).
        self.last_observation = None
        #: Why the session closed, once it has.
        self.closed_reason = None
        #: Session limits from the worker: `{"ends_at_ns", "grace_s"}`, if any.
        self.limits = None
        #: Warnings from the worker (e.g. the session limit is near), in order.
        self.warnings = []
        #: Messages on our keys that did not decode (counted, never raised).
        self.malformed = 0
        # The session's secret and its two counters (docs/protocol.md section 5.4): both count
        # from 1 in each session.
        self._capability = None
        self._seq = 0
        self._control_seq = 0
        self._session = None
        self._token = None
        self._subscribers = []
        self._publisher = None
        self._cond = threading.Condition()
        self._obs = None
        self._obs_serial = 0
        self._events = collections.deque()

    # -- connection --------------------------------------------------------------------------

    def open(self):
        """Opens the Zenoh session (client mode, explicit endpoints, no multicast scouting)."""
        if self._session is not None:
            return self
        zenoh = _zenoh()
        if self.zenoh_config:
            config = zenoh.Config.from_file(self.zenoh_config)
        else:
            config = zenoh.Config()
        config.insert_json5("mode", json.dumps("client"))
        config.insert_json5("connect/endpoints", json.dumps(self.connect))
        config.insert_json5("scouting/multicast/enabled", "false")
        try:
            self._session = zenoh.open(config)
        except Exception as e:  # zenoh raises its own ZError
            raise CorralError(f"cannot connect to {self.connect}: {e}") from e
        # The liveliness token is declared once a session is assigned (`_enter_session`); it
        # could as well be declared here (the Rust clients do): the worker only needs it
        # within its grace period of the session's opening (docs/protocol.md section 1).
        return self

    def close(self):
        """Closes the Zenoh session (without ending the session on the worker)."""
        self._undeclare_session_keys()
        if self._token is not None:
            self._token.undeclare()
            self._token = None
        if self._session is not None:
            self._session.close()
            self._session = None

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc):
        self.close()
        return False

    # -- queries -----------------------------------------------------------------------------

    def _query(self, key, payload):
        """The first reply to a query that decodes, as `(name, value)`."""
        zenoh = _zenoh()
        replies = self._session.get(
            key,
            payload=payload,
            timeout=self.reply_timeout,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        last = None
        for reply in replies:
            if reply.ok is not None:
                try:
                    return cw.decode_message(reply.ok.payload.to_bytes())
                except cw.WireError as e:
                    self.malformed += 1
                    last = f"malformed reply: {e}"
            else:
                last = f"error reply: {reply.err.payload.to_bytes().decode('utf-8', 'replace')}"
        raise CorralError(f"{key}: {last or f'no reply within {self.reply_timeout} s'}")

    def join(self):
        """Joins through the coordinator; returns the `Assignment` (a dict with `session_id`,
        `task_id`, `embodiment`, `instruction`, `control_rate_hz`, `max_episodes`,
        `action_space`, `lockstep`, ...). Retries while the coordinator says work may come,
        up to `join_timeout`. Raises `JoinRefused` or `NoWork`."""
        self.open()
        request = cw.encode_join(self.operator_id, self.token, self.client)
        deadline = time.monotonic() + self.join_timeout
        last = "coordinator not reachable"
        while True:
            try:
                name, reply = self._query(key_join(self.operator_id), request)
            except CorralError as e:
                name, reply, last = None, None, str(e)
            if name == "JoinReply":
                if reply["type"] == "Assigned":
                    self._enter_session(reply["value"])
                    return self.assignment
                if reply["type"] == "Refused":
                    raise JoinRefused(reply["reason"])
                if not reply["retry"]:
                    raise NoWork(reply["reason"])
                last = reply["reason"]
            elif name is not None:
                last = f"unexpected reply {name}"
            if time.monotonic() >= deadline:
                raise CorralError(f"no assignment within {self.join_timeout} s: {last}")
            time.sleep(0.25)

    def _enter_session(self, assignment):
        """Subscribes to a session's observations and events before anything is asked of it,
        so no event can be missed."""
        zenoh = _zenoh()
        self._undeclare_session_keys()
        with self._cond:
            self._obs = None
            self._events.clear()
        capability = assignment.get("capability")
        if not isinstance(capability, bytes) or len(capability) != cw.KEY_LEN:
            raise CorralError("the assignment carries no session capability")
        self._capability = capability
        self._seq = 0
        self._control_seq = 0
        self.assignment = {k: v for k, v in assignment.items() if k != "capability"}
        self.episode = None
        self.closed_reason = None
        sid = assignment["session_id"]
        self._subscribers = [
            self._session.declare_subscriber(key_obs(self.operator_id, sid), self._on_observation),
            self._session.declare_subscriber(key_event(self.operator_id, sid), self._on_event),
        ]
        self._publisher = self._session.declare_publisher(
            key_action(self.operator_id, sid),
            congestion_control=zenoh.CongestionControl.DROP,
            priority=zenoh.Priority.INTERACTIVE_HIGH,
            express=True,
        )
        if self._token is None:
            # Held for as long as the client runs: its absence for longer than the worker's
            # grace period (60 s by default) closes the session.
            self._token = self._session.liveliness().declare_token(key_alive_operator(self.operator_id))

    def _undeclare_session_keys(self):
        for s in self._subscribers:
            s.undeclare()
        self._subscribers = []
        if self._publisher is not None:
            self._publisher.undeclare()
            self._publisher = None

    # Zenoh calls these on its own threads.
    def _on_observation(self, sample):
        try:
            obs = cw.decode_observation(sample.payload.to_bytes())
        except cw.WireError:
            self.malformed += 1
            return
        with self._cond:
            self._obs = obs
            self._obs_serial += 1
            self._cond.notify_all()

    def _on_event(self, sample):
        try:
            event = cw.decode_session_event(sample.payload.to_bytes())
        except cw.WireError:
            self.malformed += 1
            return
        with self._cond:
            self._events.append(event["kind"])
            self._cond.notify_all()

    # -- session control ---------------------------------------------------------------------

    def _control(self, command):
        self._require_session()
        sid = self.assignment["session_id"]
        # A fresh number for every query, retries included: the worker refuses a seq it has
        # seen.
        self._control_seq += 1
        request = cw.encode_session_control(sid, self.operator_id, command, self._control_seq, self._capability)
        name, value = self._query(key_control(self.operator_id, sid), request)
        if name == "Ack":
            return
        if name == "Refused":
            raise CommandRefused(command, value["reason"])
        raise CorralError(f"unexpected reply {name} to {command}")

    def _require_session(self):
        if self.assignment is None:
            raise CorralError("not joined: call join() first")
        if self.closed_reason is not None:
            raise SessionClosed(self.closed_reason)

    def _drain(self, wait_s):
        """Applies every queued event, waiting up to `wait_s` for a SessionClosed."""
        deadline = time.monotonic() + wait_s
        while self.closed_reason is None:
            kind = self._next_event(deadline)
            if kind is None:
                return
            self._handle_event(kind)
        with self._cond:
            while self._events:
                self._handle_event(self._events.popleft())

    def _next_event(self, deadline):
        """The next queued event, waiting until `deadline` (monotonic); None on timeout."""
        with self._cond:
            while not self._events:
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)
            return self._events.popleft()

    def _handle_event(self, kind):
        """Applies session-wide events; returns the event for the caller's own handling."""
        t = kind["type"]
        if t == "Limits":
            self.limits = {"ends_at_ns": kind["ends_at_ns"], "grace_s": kind["grace_s"]}
        elif t == "Warning":
            self.warnings.append(kind["message"])
        elif t == "SessionClosed":
            self.closed_reason = kind["reason"]
            self.episode = None
        elif t == "Reassigned":
            # The worker died: continue in the new session (new keys, another worker, counters
            # from 1). Its capability is sealed with the current one. The running episode, if
            # any, is lost.
            assignment = dict(kind["assignment"])
            assignment["capability"] = cw.unseal_capability(
                self._capability, assignment["session_id"], assignment["capability"]
            )
            self.episode = None
            self._enter_session(assignment)
            kind = {**kind, "assignment": self.assignment}
        return kind

    def start_episode(self):
        """Starts the next episode and waits for it to start; returns its `EpisodeStarted`
        fields (`episode_id`, `instruction`, `seed`, `index`). Raises `SessionClosed` when the
        session has ended (its episode or time limit)."""
        self._require_session()
        self._control("StartEpisode")
        deadline = time.monotonic() + self.reply_timeout
        while True:
            kind = self._next_event(deadline)
            if kind is None:
                raise CorralError(f"no EpisodeStarted within {self.reply_timeout} s")
            kind = self._handle_event(kind)
            if kind["type"] == "EpisodeStarted":
                self.episode = kind
                return kind
            if kind["type"] == "SessionClosed":
                raise SessionClosed(kind["reason"])
            if kind["type"] == "Reassigned":
                # Ask the new session instead.
                return self.start_episode()

    def end_episode(self):
        """Ends the running episode now; the worker records it (`Success` if the task's
        success condition holds at the last step, else `Failure`). `observations()` then
        finishes as usual. If the episode ended itself meanwhile (success, failure, step
        limit), the worker's refusal is taken as "already ended": its EpisodeEnded is on the
        way."""
        try:
            self._control("EndEpisode")
        except CommandRefused as e:
            if e.reason != NO_EPISODE_RUNNING:
                raise

    def discard(self):
        """Aborts the running episode and throws it away (re-record)."""
        self._control("Discard")

    def end_session(self):
        """Ends the session (after the running episode) and waits for the worker to close it;
        returns the reason it gives."""
        if self.assignment is None:
            return None
        self._drain(0.0)
        if self.closed_reason is not None:
            return self.closed_reason
        try:
            self._control("EndSession")
        except CorralError:
            # The worker may have closed the session meanwhile (plan complete, time limit):
            # its SessionClosed event is then on its way.
            self._drain(2.0)
            if self.closed_reason is not None:
                return self.closed_reason
            raise
        deadline = time.monotonic() + self.reply_timeout
        while self.closed_reason is None:
            kind = self._next_event(deadline)
            if kind is None:
                raise CorralError(f"session not closed within {self.reply_timeout} s")
            self._handle_event(kind)
        return self.closed_reason

    # -- the episode loop --------------------------------------------------------------------

    def observations(self):
        """Yields the running episode's observations (dicts, see `corral_wire`), one per
        worker step, until the episode ends; then `last_episode` holds its outcome. The final
        observation (`done`) is not yielded, as no action answers it: it is in
        `last_observation`. Answer each one with `send_action`: in lockstep the worker steps
        once per accepted action; otherwise it steps at `control_rate_hz` with the latest.
        Raises `CorralError` when nothing arrives for `reply_timeout` seconds."""
        if self.episode is None:
            raise CorralError("no episode running: call start_episode() first")
        episode_id = self.episode["episode_id"]
        seen_serial = 0
        answered = {}  # step -> when it was last handed out
        while True:
            deadline = time.monotonic() + self.reply_timeout
            obs = None
            with self._cond:
                while not self._events and self._obs_serial == seen_serial:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        raise CorralError(
                            f"no observation or event for {self.reply_timeout} s in episode {episode_id}"
                        )
                    self._cond.wait(left)
                event = self._events.popleft() if self._events else None
                if event is None:
                    seen_serial = self._obs_serial
                    obs = self._obs
            if event is not None:
                kind = self._handle_event(event)
                t = kind["type"]
                if t == "EpisodeEnded" and kind["episode_id"] == episode_id:
                    self.last_episode = {k: kind[k] for k in ("episode_id", "outcome", "steps")}
                    self.episode = None
                    return
                if t in ("SessionClosed", "Reassigned"):
                    self.last_episode = {"episode_id": episode_id, "outcome": "Aborted", "steps": None}
                    return
                continue
            if obs is None or obs["episode_id"] != episode_id:
                continue
            self.last_observation = obs
            if obs["done"]:
                continue  # EpisodeEnded follows once the worker has stored the episode
            at = answered.get(obs["step"])
            now = time.monotonic()
            if at is not None and now - at < RESEND_AFTER_S:
                continue
            answered = {obs["step"]: now}
            yield obs

    def send_action(self, payload, clip=True):
        """Publishes an action for the running episode, MAC'd with the session's capability;
        returns its sequence number (1, 2, 3, ... over the session). `payload`
        comes from `corral_wire`'s constructors (`joint_efforts([...])`, `discrete(1)`, ...).
        With `clip`, continuous values are first clipped to the assignment's action space (the
        worker clips too, but then records that it had to)."""
        if self.episode is None:
            raise CorralError("no episode running")
        if clip:
            payload = clip_payload(self.assignment["action_space"], payload)
        self._seq += 1
        data = cw.encode_action(
            self.assignment["session_id"],
            self.episode["episode_id"],
            self.operator_id,
            self._seq,
            time.time_ns(),
            payload,
            self._capability,
        )
        self._publisher.put(data)
        return self._seq


# ---------------------------------------------------------------------------------------------
# Action spaces and simple policies.


def clip_payload(space, payload):
    """`payload` with each continuous value clipped to the space's `[low, high]` (values in
    the layout of the protocol: joint values in order; end-effector translation, rotation,
    then gripper). Other payloads and mismatched sizes come back unchanged."""
    low, high = space["low"], space["high"]

    def clip(i, v):
        if i >= len(low) or i >= len(high) or not math.isfinite(v):
            return v
        return min(max(v, low[i]), high[i])

    t = payload["type"]
    if t in ("JointPositions", "JointEfforts"):
        return {"type": t, "value": [clip(i, v) for i, v in enumerate(payload["value"])]}
    if t == "Gripper":
        return {"type": t, "value": clip(0, payload["value"])}
    if t == "EndEffectorDelta":
        g = payload.get("gripper")
        return cw.end_effector_delta(
            [clip(i, v) for i, v in enumerate(payload["translation"])],
            [clip(3 + i, v) for i, v in enumerate(payload["rotation"])],
            None if g is None else clip(6, g),
        )
    return payload


def neutral_action(space, obs=None):
    """The action that holds still: zero efforts, the measured joint positions, a zero
    end-effector delta with the gripper open, the gripper open, discrete choice 0."""
    kind = space["kind"]["type"]
    n = len(space["low"])
    if kind == "JointEfforts":
        return cw.joint_efforts([0.0] * n)
    if kind == "JointPositions":
        q = obs["state"]["joint_positions"] if obs else [0.5 * (a + b) for a, b in zip(space["low"], space["high"])]
        return cw.joint_positions(q)
    if kind == "EndEffectorDelta":
        return cw.end_effector_delta([0.0] * 3, [0.0] * 3, 0.0 if n > 6 else None)
    if kind == "Gripper":
        return cw.gripper(0.0)
    return cw.discrete(0)


def _wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def pendulum_policy(obs, max_torque=2.0):
    """Swing-up by energy pumping, then a PD balance near the top (θ = 0 is upright; the rod
    is m = 1 kg, l = 1 m, g = 10 m/s², as in docs of the pendulum task)."""
    theta = _wrap(obs["state"]["joint_positions"][0])
    omega = obs["state"]["joint_velocities"][0]
    if abs(theta) < 0.5:
        u = -(10.0 * theta + 2.0 * omega)
    else:
        inertia = 1.0 / 3.0  # m l² / 3 about the pivot
        # Energy relative to resting upright: 0 is just enough to reach the top.
        energy = 0.5 * inertia * omega * omega - 5.0 * (1.0 - math.cos(theta))
        direction = 1.0 if omega >= 0.0 else -1.0
        u = max_torque * max(-1.0, min(1.0, -4.0 * energy)) * direction
    return cw.joint_efforts([max(-max_torque, min(max_torque, u))])


def cartpole_policy(obs):
    """Linear state feedback on [x, ẋ, θ, θ̇], pushing right (1) when the sum is positive
    (θ > 0 leans towards +x)."""
    q, v = obs["state"]["joint_positions"], obs["state"]["joint_velocities"]
    s = 0.05 * q[0] + 0.1 * v[0] + 1.0 * _wrap(q[1]) + 0.2 * v[1]
    return cw.discrete(1 if s > 0.0 else 0)


def policy_for(assignment):
    """A scripted policy (observation → action payload) for the assigned task."""
    task, space = assignment["task_id"], assignment["action_space"]
    if task == "pendulum-swingup" and space["kind"]["type"] == "JointEfforts":
        return pendulum_policy
    if task == "cartpole-balance" and space["kind"]["type"] == "Discrete":
        return cartpole_policy
    return lambda obs: neutral_action(space, obs)


# ---------------------------------------------------------------------------------------------
# The program.


def run(args):
    client = CorralClient(
        args.connect,
        args.operator,
        args.token,
        reply_timeout=args.reply_timeout,
        join_timeout=args.join_timeout,
        zenoh_config=args.zenoh_config,
    )
    recorded = 0
    with client:
        a = client.join()
        print(
            f"joined: session {a['session_id']} on worker {a['worker_id']}, task {a['task_id']} "
            f"({a['embodiment']}), {a['action_space']['kind']['type']} at {a['control_rate_hz']:g} Hz"
            f"{', lockstep' if a['lockstep'] else ''}: {a['instruction']}",
            flush=True,
        )
        while recorded < args.episodes:
            try:
                started = client.start_episode()
            except SessionClosed as e:
                # Episode limit of the session: ask for a new one.
                print(f"session closed ({e}); joining again", flush=True)
                a = client.join()
                continue
            policy = policy_for(client.assignment)
            sent = 0
            for obs in client.observations():
                if args.max_steps and obs["step"] >= args.max_steps:
                    client.end_episode()
                    break
                client.send_action(policy(obs))
                sent += 1
            if client.episode is not None:
                # Ended by us: wait for the worker to record it (no more actions).
                for _ in client.observations():
                    pass
            ended = client.last_episode
            last = client.last_observation or {}
            print(
                f"episode {ended['episode_id']} (index {started['index']}, seed {started['seed']}): "
                f"{ended['outcome']} after {ended['steps']} steps, {sent} actions sent, "
                f"final reward {last.get('reward', float('nan')):.3f}",
                flush=True,
            )
            if ended["outcome"] != "Aborted":
                recorded += 1
        reason = client.end_session()
        print(f"done: {recorded} episodes recorded as {args.operator}; session closed: {reason}", flush=True)
    return 0


def main(argv=None):
    p = argparse.ArgumentParser(description="corral operator client: join, drive scripted episodes, exit.")
    p.add_argument("--connect", action="append", required=True, help="Zenoh endpoint of the corral router, e.g. tcp/127.0.0.1:7447 (repeatable)")
    p.add_argument("--operator", required=True, help="operator id, as registered with the coordinator")
    p.add_argument("--token", required=True, help="the operator's token")
    p.add_argument("--episodes", type=int, default=1, help="episodes to record (default 1)")
    p.add_argument("--max-steps", type=int, default=0, help="end each episode after this many steps (EndEpisode); 0: let the task end it")
    p.add_argument("--reply-timeout", type=float, default=10.0, help="longest wait for any reply, observation or event, s")
    p.add_argument("--join-timeout", type=float, default=60.0, help="how long to keep asking for work, s")
    p.add_argument("--zenoh-config", help="a Zenoh JSON5 config file (TLS, auth); endpoints above apply on top")
    args = p.parse_args(argv)
    if args.episodes < 1:
        p.error("--episodes must be at least 1")
    try:
        return run(args)
    except (JoinRefused, NoWork) as e:
        print(f"corral_client: {type(e).__name__}: {e}", file=sys.stderr)
        return 2
    except CorralError as e:
        print(f"corral_client: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
