; Sandwich recipe (bottom to top): bread_slice1 -> ham -> cheese -> tomato -> cucumber -> bread_slice2
; sgdt-spec task=sandwich seed=1 recipe=ham changed=0 order=bread_slice1,ham,cheese,tomato,cucumber,bread_slice2
; sgdt-layout bread_slice1 -0.4048 0.5852 0.0
; sgdt-layout bread_slice2 -0.3856 0.3902 0.0
; sgdt-layout bacon 0.3888 0.583 0.0
; sgdt-layout cheese -0.6023 0.5817 0.0
; sgdt-layout tomato 0.589 0.3993 0.0
; sgdt-layout cucumber 0.824 0.6231 0.0
; sgdt-layout ham -0.8119 0.4125 0.0
; sgdt-layout beef_patty 1.0112 0.6021 0.0
(define (problem sandwich-ham-6-c0-s1)
  (:domain sandwich-making)
  (:objects
    chad dave - robot
    cutting_board - location
    bread_slice1 bread_slice2 bacon cheese tomato cucumber ham beef_patty - food)
  (:init
    (gripper-free chad)
    (gripper-free dave)
    (top cutting_board)
    (on-table bread_slice1)
    (on-table bread_slice2)
    (on-table bacon)
    (on-table cheese)
    (on-table tomato)
    (on-table cucumber)
    (on-table ham)
    (on-table beef_patty)
    (belongs-to bread_slice1 dave)
    (belongs-to bread_slice2 dave)
    (belongs-to bacon chad)
    (belongs-to cheese dave)
    (belongs-to tomato chad)
    (belongs-to cucumber chad)
    (belongs-to ham dave)
    (belongs-to beef_patty chad)
    (next-item bread_slice1 cutting_board)
    (next-item ham bread_slice1)
    (next-item cheese ham)
    (next-item tomato cheese)
    (next-item cucumber tomato)
    (next-item bread_slice2 cucumber)
  )
  (:goal (and
    (on bread_slice1 cutting_board)
    (on ham bread_slice1)
    (on cheese ham)
    (on tomato cheese)
    (on cucumber tomato)
    (on bread_slice2 cucumber)
  )))
