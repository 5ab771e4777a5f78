"""Lockstep integrity, pure logic (nodes/lockstep.py): which command drives which step."""

from __future__ import annotations

import random

from origami_rc_ros.nodes.lockstep import CommandSequence, LockstepCounts, lockstep_problems


def test_one_writer_in_order_is_accepted_whatever_its_first_number():
    for seq0 in (1, 7):                      # a writer that published before: its numbers go on
        seq = CommandSequence()
        assert all(seq.offer(seq0 + k, k) is None for k in range(100))
        assert not seq.refused


def test_duplicate_late_and_ahead_are_refused_by_name():
    seq = CommandSequence()
    assert seq.offer(1, 0) is None
    assert seq.offer(1, 1) == 'duplicate'            # step 0's again
    assert seq.offer(3, 1) == 'ahead'                # step 2's while step 1 waits: 2 was lost
    seq.miss(1)                                      # step 1 ran on the missing policy
    assert seq.offer(2, 2) == 'late'                 # step 1's command, after its step
    assert seq.offer(3, 2) is None
    assert dict(seq.refused) == {'duplicate': 1, 'ahead': 1, 'late': 1} and seq.late == 1


def test_a_second_writer_is_always_caught():
    """Two writers both number their samples 1, 2, 3, ...: however their samples interleave,
    at least one of the second writer's (or the readout's, displaced by it) is refused."""
    rng = random.Random(0)
    for trial in range(200):
        n_fight = rng.randint(1, 30)
        readout = [('readout', s) for s in range(1, 61)]
        fighter = [('fighter', s) for s in range(1, n_fight + 1)]
        merged, i, j = [], 0, 0
        while i < len(readout) or j < len(fighter):      # a random interleaving, each in order
            if j < len(fighter) and (i == len(readout) or rng.random() < 0.3):
                merged.append(fighter[j])
                j += 1
            else:
                merged.append(readout[i])
                i += 1
        seq, queued, accepted = CommandSequence(), 0, []
        for who, s in merged:
            if seq.offer(s, queued) is None:
                accepted.append(who)
                queued += 1
        assert sum(seq.refused.values()) >= 1, (trial, merged[:10])


def test_problems_name_each_cause_and_an_intact_run_has_none():
    assert lockstep_problems(LockstepCounts(), last_step=100, needed_step=100) == []
    assert lockstep_problems(None) == ['no simulator status was received']
    p = lockstep_problems(LockstepCounts(missed=2, refused=5, late=1), last_step=99,
                          needed_step=100)
    assert len(p) == 4
    assert '2 step(s) ran without their command' in p[0]
    assert '1 command(s) arrived after their step' in p[1]
    assert '4 command(s) refused' in p[2]
    assert 'covers step 99' in p[3] and 'needs 100' in p[3]
    assert LockstepCounts(1, 2, 1).to_dict() == {'missed_commands': 1, 'refused_commands': 2,
                                                 'late_commands': 1}
