(define (problem corridor_tidy)
    (:domain tidy)
    (:objects
        robot - agent
        room_a room_b room_c room_d room_e - room
        wrapper can bin_1 bin_2 - item
    )
    (:init
        (neighbor room_a room_b) (neighbor room_b room_a)
        (neighbor room_b room_c) (neighbor room_c room_b)
        (neighbor room_c room_d) (neighbor room_d room_c)
        (neighbor room_d room_e) (neighbor room_e room_d)
        (agent_at robot room_b)
        (item_at wrapper room_b) (item_at can room_e)
        (item_at bin_1 room_a) (item_at bin_2 room_d)
        (item_pickable wrapper) (item_accessible wrapper)
        (item_pickable can) (item_accessible can)
        (item_is_rubbish_bin bin_1) (item_accessible bin_1)
        (item_is_rubbish_bin bin_2) (item_accessible bin_2)
    )
    (:goal (and (item_disposed wrapper) (item_disposed can)))
)
