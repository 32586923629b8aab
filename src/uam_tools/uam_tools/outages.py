"""What process faults cost a run, read from its recording: the steps each process missed.

The launcher knows when a process died, was restarted or was stopped (wall time); the
recording knows, per traffic step, which process answered it: an avoidance host answers with
``/uam/commands`` for its aircraft (``id % host_count == host_index``), guidance with
``/uam/guidance_status``; a recorder outage shows as steps missing from the record. Both are
joined on the wall clock (the recorder stamps messages with wall time), so every outage and
stall gets the steps it cost. rclpy is imported only to decode
messages (``uam_tools.recording.read_decoded``).
"""

import dataclasses

import numpy as np


@dataclasses.dataclass
class Answers:
    """Per traffic step of a recording: when it was published and who answered it."""

    traffic_ns: dict[int, int]                  # step -> log time of its traffic [ns, wall]
    host_expected: dict[int, set[int]]          # host index -> steps it had aircraft in
    host_answered: dict[int, set[int]]          # host index -> steps it sent commands for
    guidance_answered: set[int]                 # steps guidance acknowledged
    log_ns: dict[str, np.ndarray]               # topic -> sorted log times of its messages
    unknown: set[int] = dataclasses.field(default_factory=set)  # steps the record cannot judge

    @property
    def steps(self) -> int:
        """Traffic steps recorded."""
        return len(self.traffic_ns)

    def unrecorded(self) -> list[int]:
        """Steps up to the last recorded one (steps count from 0) whose traffic is not
        recorded.
        """
        if not self.traffic_ns:
            return []
        return sorted(set(range(max(self.traffic_ns) + 1)) - set(self.traffic_ns))

    def missed(self, process: str) -> list[int]:
        """Steps ``process`` ('avoid<i>', 'guidance', 'recorder') should have answered (or
        recorded) and did not.
        """
        if process.startswith('avoid') and process[5:].isdigit():
            index = int(process[5:])
            return sorted(self.host_expected.get(index, set())
                          - self.host_answered.get(index, set()) - self.unknown)
        if process == 'guidance':
            return sorted(set(self.traffic_ns) - self.guidance_answered - self.unknown)
        if process == 'recorder':
            return self.unrecorded()
        return []

    def forget_recorder_gap(self, died_ns: int, restarted_ns: int,
                            slack_ns: int = 1_000_000_000) -> None:
        """Steps published while the recorder was down, and before the restarted recorder
        received each answering topic again, say nothing about who answered them.
        """
        for topic in ('/uam/commands', '/uam/guidance_status'):
            times = self.log_ns.get(topic, np.zeros(0, dtype=np.int64))
            after = times[times >= restarted_ns]
            back_ns = int(after[0]) if len(after) else None
            for step, t_ns in self.traffic_ns.items():
                if t_ns >= died_ns - slack_ns and (back_ns is None or t_ns < back_ns):
                    self.unknown.add(step)


def read_answers(path, host_count: int, with_guidance: bool) -> Answers:
    """Scan a recording for the traffic steps and who answered each.

    Args:
        path: the run's bag (directory) or MCAP file; unfinished files are read up to their
            damage.
        host_count: avoidance hosts of the run (aircraft ``i`` is hosted by ``i % host_count``).
        with_guidance: whether guidance acknowledges steps (lock-step with our guidance).
    """
    from uam_common.conversions import commands_from_msg
    from uam_tools.recording import read_decoded

    traffic_ns: dict[int, int] = {}
    expected: dict[int, set[int]] = {}
    answered: dict[int, set[int]] = {}
    guidance: set[int] = set()
    times: dict[str, list[int]] = {}
    topics = ['/uam/traffic', '/uam/commands'] + (['/uam/guidance_status'] if with_guidance
                                                  else [])
    for topic, log_time_ns, msg in read_decoded(path, topics=topics, allow_incomplete=True):
        times.setdefault(topic, []).append(int(log_time_ns))
        if topic == '/uam/traffic':
            step = int(msg.step)
            traffic_ns.setdefault(step, int(log_time_ns))
            ids = np.frombuffer(msg.aircraft_ids, dtype=np.uint32).astype(np.int64)
            for host in np.unique(ids % host_count).tolist():
                expected.setdefault(int(host), set()).add(step)
        elif topic == '/uam/commands':
            step, ids, _v, excluded = commands_from_msg(msg)
            for host in np.unique(np.concatenate([ids, excluded]) % host_count).tolist():
                answered.setdefault(int(host), set()).add(step)
        else:
            guidance.add(int(msg.step))
    # The final traffic message (state after the last step) is answered by nobody.
    if traffic_ns:
        final = max(traffic_ns)
        for steps in expected.values():
            steps.discard(final)
        guidance.add(final)
    log_ns = {topic: np.sort(np.array(values, dtype=np.int64)) for topic, values in times.items()}
    return Answers(traffic_ns, expected, answered, guidance, log_ns)


def steps_of(answers: Answers, process: str, since_ns: int, slack_ns: int = 1_000_000_000
             ) -> dict:
    """The run of consecutive steps ``process`` missed from wall time ``since_ns`` on.

    Returns:
        {'first_step', 'last_step', 'missed_steps', 'back_at_step', 'back_after_s'} (None
        where nothing was missed; back_after_s: wall seconds from the fault to the traffic of
        the first step answered again). The run starts at the first missed step whose traffic
        went out after ``since_ns - slack_ns`` (the step in flight when the fault began).
    """
    missed = answers.missed(process)
    start = next((s for s in missed if answers.traffic_ns.get(s, 0) >= since_ns - slack_ns),
                 None)
    if start is None:
        return {'first_step': None, 'last_step': None, 'missed_steps': 0, 'back_at_step': None,
                'back_after_s': None}
    missed_set = set(missed)
    ordered = sorted(answers.traffic_ns)
    position = ordered.index(start)
    last = start
    for step in ordered[position:]:
        if step in missed_set:
            last = step
        else:
            break
    later = [s for s in ordered if s > last]
    count = sum(1 for s in ordered[position:] if s <= last and s in missed_set)
    back = later[0] if later else None
    back_after_s = (None if back is None
                    else round((answers.traffic_ns[back] - since_ns) * 1e-9, 3))
    return {'first_step': start, 'last_step': last, 'missed_steps': count,
            'back_at_step': back, 'back_after_s': back_after_s}


def annotate(info: dict, path, host_count: int, with_guidance: bool) -> dict:
    """Add the steps to every outage and stall of ``info`` (the launcher's record), and the
    steps each process missed over the whole run.
    """
    answers = read_answers(path, host_count, with_guidance)
    for outage in info.get('outages', []):
        if outage['process'] == 'recorder':
            answers.forget_recorder_gap(outage['died_unix_ns'],
                                        outage.get('restarted_unix_ns') or 2 ** 62)
    for outage in info.get('outages', []):
        if outage['process'] == 'recorder':
            outage.update(_recorder_gap(answers, outage['died_unix_ns']))
        else:
            outage.update(steps_of(answers, outage['process'], outage['died_unix_ns']))
    for stall in info.get('stalls', []):
        stall.update(steps_of(answers, stall['process'], stall['since_unix_ns']))
    processes = [f'avoid{i}' for i in range(host_count)] + (['guidance'] if with_guidance
                                                            else []) + ['recorder']
    info['steps_without_answer'] = {p: len(answers.missed(p)) for p in processes}
    info['recorded_steps'] = answers.steps
    info['steps_unjudged'] = len(answers.unknown)
    return info


def _recorder_gap(answers: Answers, since_ns: int) -> dict:
    """The steps a recorder outage left out of the record: the first gap after it died."""
    before = [s for s, t in answers.traffic_ns.items() if t < since_ns]
    last_before = max(before) if before else -1
    gap = [s for s in answers.unrecorded() if s > last_before]
    if not gap:
        return {'first_step': None, 'last_step': None, 'missed_steps': 0, 'back_at_step': None,
                'back_after_s': None}
    run = [gap[0]]
    for step in gap[1:]:
        if step != run[-1] + 1:
            break
        run.append(step)
    back = run[-1] + 1 if run[-1] + 1 in answers.traffic_ns else None
    back_after_s = (None if back is None
                    else round((answers.traffic_ns[back] - since_ns) * 1e-9, 3))
    return {'first_step': run[0], 'last_step': run[-1], 'missed_steps': len(run),
            'back_at_step': back, 'back_after_s': back_after_s}


def markdown(info: dict) -> str:
    """The 'Process faults' section of the run report."""
    lines = ['## Process faults', '']
    outages = info.get('outages', [])
    stalls = info.get('stalls', [])
    if not outages and not stalls:
        lines.append('No process died or was stopped during the run.')
    if outages:
        lines += ['| process | pid | how it ended | at [s] | restarted after [s] | new pid | '
                  'steps missed | from step | answered again at step | after [s] |',
                  '|---|---|---|---|---|---|---|---|---|---|']
        for o in outages:
            how = f'killed by {o["signal"]}' if o.get('signal') else f'exit {o["returncode"]}'
            down = '-' if o.get('down_s') is None else f'{o["down_s"]:.1f}'
            lines.append(f'| {o["process"]} | {o["pid"]} | {how} | {o["died_s"]:.1f} | {down} | '
                         f'{o.get("new_pid") or "-"} | {o.get("missed_steps", "?")} | '
                         f'{_or_dash(o.get("first_step"))} | {_or_dash(o.get("back_at_step"))} | '
                         f'{_or_dash(o.get("back_after_s"))} |')
        lines.append('')
    if stalls:
        lines += ['| process | pid | stopped at [s] | stopped for [s] | steps missed | '
                  'from step | answered again at step |', '|---|---|---|---|---|---|---|']
        for s in stalls:
            length = '-' if s.get('stopped_s') is None else f'{s["stopped_s"]:.1f}'
            lines.append(f'| {s["process"]} | {s["pid"]} | {s["since_s"]:.1f} | {length} | '
                         f'{s.get("missed_steps", "?")} | {_or_dash(s.get("first_step"))} | '
                         f'{_or_dash(s.get("back_at_step"))} |')
        lines.append('')
    missed = info.get('steps_without_answer')
    if missed:
        lines.append('Steps without an answer over the whole run (from the recording; for the '
                     'recorder: steps not recorded): '
                     + ', '.join(f'{p} {n}' for p, n in missed.items()) + '.')
        if info.get('steps_unjudged'):
            lines.append(f'{info["steps_unjudged"]} steps went by while the recorder was down: '
                         'the record cannot say who answered them.')
    return '\n'.join(lines) + '\n'


def _or_dash(value) -> str:
    return '-' if value is None else str(value)
