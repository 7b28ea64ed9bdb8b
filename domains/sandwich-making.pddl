; Sandwich making (RoCoBench, as in the SGDT paper): two arms stack foods on the
; cutting board in recipe order. `next-item ?f ?t` fixes the recipe (?f goes on ?t);
; `top ?s` marks the surface the next item must land on; each arm picks only the
; foods on its own side of the table (`belongs-to`).
(define (domain sandwich-making)
  (:requirements :strips :typing :negative-preconditions)
  (:types
    surface robot - object
    food location - surface)
  (:predicates
    (holding ?r - robot ?f - food)
    (on-table ?f - food)
    (on ?f - food ?s - surface)
    (gripper-free ?r - robot)
    (belongs-to ?f - food ?r - robot)
    (next-item ?f - food ?s - surface)
    (top ?s - surface))

  (:action pick
    :parameters (?r - robot ?f - food)
    :precondition (and (on-table ?f) (gripper-free ?r) (belongs-to ?f ?r))
    :effect (and (holding ?r ?f) (not (on-table ?f)) (not (gripper-free ?r))))

  (:action put
    :parameters (?r - robot ?f - food ?s - surface)
    :precondition (and (holding ?r ?f) (next-item ?f ?s) (top ?s) (not (on ?f ?s)))
    :effect (and (on ?f ?s) (top ?f) (not (top ?s)) (gripper-free ?r)
                 (not (holding ?r ?f))))

  ; put-down: a held food back on the table; only a replan from a disturbed scene needs it
  (:action put-down
    :parameters (?r - robot ?f - food)
    :precondition (holding ?r ?f)
    :effect (and (on-table ?f) (gripper-free ?r) (not (holding ?r ?f)))))
