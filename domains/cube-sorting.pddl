; Cube sorting (RoCoBench's sorting task): seven panels in a row, three arms, each reaching
; three of them (`reaches`: alice panels 1-3, bob 3-5, chad 5-7, so panels 3 and 5 are
; shared). Each cube must end on its target panel (the goal's `on` facts). A cube whose target
; is out of its arm's reach is handed over: put on a shared panel by one arm and picked from
; there by the next. A panel holds one cube at a time (`clear`).
(define (domain cube-sorting)
  (:requirements :strips :typing)
  (:types robot cube panel)
  (:predicates
    (on ?c - cube ?p - panel)
    (clear ?p - panel)
    (reaches ?r - robot ?p - panel)
    (holding ?r - robot ?c - cube)
    (gripper-free ?r - robot))

  (:action pick
    :parameters (?r - robot ?c - cube ?p - panel)
    :precondition (and (on ?c ?p) (reaches ?r ?p) (gripper-free ?r))
    :effect (and (holding ?r ?c) (clear ?p) (not (on ?c ?p)) (not (gripper-free ?r))))

  (:action put
    :parameters (?r - robot ?c - cube ?p - panel)
    :precondition (and (holding ?r ?c) (reaches ?r ?p) (clear ?p))
    :effect (and (on ?c ?p) (gripper-free ?r) (not (clear ?p)) (not (holding ?r ?c)))))
