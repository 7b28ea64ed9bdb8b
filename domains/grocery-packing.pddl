; Grocery packing (RoCoBench, as in the SGDT paper): two arms pack six items into
; the six slots of a bin, taking turns; each takes the item closest to it among
; those left. The problem generator computes that order from the item positions:
; `after ?i ?p` says ?i is packed right after ?p (the first item comes after the
; bin), and `belongs-to` says whose turn packs it, alternating between the arms.
; A pick needs its predecessor packed, so the turns alternate and only one item is
; in the air at a time. The existential precondition is what lets PICK keep two
; arguments: Fast Downward and unified-planning compile it to a hidden parameter.
(define (domain grocery-packing)
  (:requirements :strips :typing :negative-preconditions :existential-preconditions)
  (:types
    item place robot - object
    slot container - place)
  (:predicates
    (holding ?r - robot ?i - item)
    (on-table ?i - item)
    (in ?i - item ?s - slot)
    (gripper-free ?r - robot)
    (belongs-to ?i - item ?r - robot)
    (after ?i - item ?p - object)
    (packed ?p - object)
    (slot-free ?s - slot))

  (:action pick
    :parameters (?r - robot ?i - item)
    :precondition (and (on-table ?i) (gripper-free ?r) (belongs-to ?i ?r)
                       (exists (?p - object) (and (after ?i ?p) (packed ?p))))
    :effect (and (holding ?r ?i) (not (on-table ?i)) (not (gripper-free ?r))))

  (:action put
    :parameters (?r - robot ?i - item ?s - slot)
    :precondition (and (holding ?r ?i) (slot-free ?s) (not (packed ?i)))
    :effect (and (in ?i ?s) (packed ?i) (not (slot-free ?s)) (gripper-free ?r)
                 (not (holding ?r ?i)))))
