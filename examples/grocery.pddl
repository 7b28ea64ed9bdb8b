; Packing order (alternate turns, closest item first): alice: banana, bob: apple, alice: cereal, bob: soda_can, alice: milk, bob: bread
; sgdt-spec task=grocery seed=1 recipe=None changed=0 order=banana,apple,cereal,soda_can,milk,bread
; sgdt-layout apple -0.2336 0.5955 0.3116
; sgdt-layout banana -0.2736 0.4127 0.2397
; sgdt-layout milk -0.5085 0.6144 -1.2366
; sgdt-layout soda_can -0.0523 0.5817 -0.6088
; sgdt-layout bread -0.7648 0.5881 1.5731
; sgdt-layout cereal -0.061 0.3993 3.0206
(define (problem grocery-s1)
  (:domain grocery-packing)
  (:objects
    alice bob - robot
    bin - container
    bin_front_left bin_front_middle bin_front_right bin_back_left bin_back_middle bin_back_right - slot
    apple banana milk soda_can bread cereal - item)
  (:init
    (gripper-free alice)
    (gripper-free bob)
    (packed bin)
    (slot-free bin_front_left)
    (slot-free bin_front_middle)
    (slot-free bin_front_right)
    (slot-free bin_back_left)
    (slot-free bin_back_middle)
    (slot-free bin_back_right)
    (on-table apple)
    (on-table banana)
    (on-table milk)
    (on-table soda_can)
    (on-table bread)
    (on-table cereal)
    (belongs-to apple bob)
    (belongs-to banana alice)
    (belongs-to milk alice)
    (belongs-to soda_can bob)
    (belongs-to bread bob)
    (belongs-to cereal alice)
    (after banana bin)
    (after apple banana)
    (after cereal apple)
    (after soda_can cereal)
    (after milk soda_can)
    (after bread milk)
  )
  (:goal (and
    (packed apple)
    (packed banana)
    (packed milk)
    (packed soda_can)
    (packed bread)
    (packed cereal)
  )))
