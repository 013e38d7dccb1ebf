"""The grounder's operators carry exactly the masks the GroundOperator constructor computes.

The grounder builds most operators column-wise, with their bitset masks
computed from whole columns of fact ids (see ``grounding._instantiate_ordered``);
these tests pin that down on a domain where effects overlap the precondition
(an add of a required fact, a delete of an added fact, a delete of a forbidden
fact) and where a precondition both requires and forbids one fact.
"""

from __future__ import annotations

from delta.pddl.parser import parse_domain, parse_problem
from delta.planning.grounding import clear_cache, ground
from delta.planning.task import GroundOperator, GroundTask

DOMAIN = """
(define (domain masks)
  (:requirements :strips :typing :negative-preconditions)
  (:types place thing)
  (:predicates (at ?t - thing ?p - place) (free ?p - place) (held ?t - thing)
               (marked ?p - place) (link ?a - place ?b - place))
  ; adds a fact it requires (at ?t ?b when ?a = ?b) and deletes a fact it adds
  (:action move
    :parameters (?t - thing ?a - place ?b - place)
    :precondition (and (at ?t ?a) (link ?a ?b) (not (marked ?b)))
    :effect (and (not (at ?t ?a)) (at ?t ?b) (not (free ?b)) (free ?a)))
  ; requires (free ?p) and forbids (free ?q): no operator when ?p = ?q
  (:action swap
    :parameters (?p - place ?q - place)
    :precondition (and (free ?p) (not (free ?q)))
    :effect (and (not (free ?p)) (free ?q) (marked ?p)))
  ; deletes a fact it must not hold
  (:action grab
    :parameters (?t - thing ?p - place)
    :precondition (and (at ?t ?p) (not (held ?t)) (not (marked ?p)))
    :effect (and (held ?t) (not (held ?t)) (not (marked ?p)) (marked ?p)))
)
"""

PROBLEM = """
(define (problem masks-1)
  (:domain masks)
  (:objects a b c - place box ball - thing)
  (:init (at box a) (at ball b) (free c) (link a b) (link b c) (link c a) (link a a))
  (:goal (and (at box c) (held ball)))
)
"""


def _task() -> GroundTask:
    domain = parse_domain(DOMAIN)
    problem = parse_problem(PROBLEM, domain)
    clear_cache()
    return ground(domain, problem)


def test_operator_masks_equal_the_constructors() -> None:
    task = _task()
    assert task.operators
    for op in task.operators:
        ref = GroundOperator(
            op.action, op.args, op.pre, op.pre_neg, op.add, op.delete, op.cost, op.cond_effects
        )
        assert op == ref
        for name in ("pre_mask", "pre_neg_mask", "add_mask", "del_mask"):
            assert getattr(op, name) == getattr(ref, name), (op.name, name)


def test_overlapping_literals_are_filtered() -> None:
    task = _task()
    by_name = {op.name: op for op in task.operators}
    for op in task.operators:
        # the tuples are sorted, duplicate-free and the no-op parts are dropped
        for ids in (op.pre, op.pre_neg, op.add, op.delete):
            assert list(ids) == sorted(set(ids))
        assert not set(op.pre) & set(op.pre_neg)
        assert not set(op.add) & set(op.pre)
        assert not set(op.delete) & (set(op.add) | set(op.pre_neg))
    # (at box a) is required and added by the self-loop: the add is dropped
    loop = by_name["(move box a a)"]
    at_box_a = task.fact_ids[next(f for f in task.facts if str(f) == "(at box a)")]
    assert at_box_a in loop.pre and at_box_a not in loop.add and at_box_a not in loop.delete
    # swap with ?p = ?q requires and forbids one fact: no such operator
    assert not any(op.action == "swap" and op.args[0] == op.args[1] for op in task.operators)
