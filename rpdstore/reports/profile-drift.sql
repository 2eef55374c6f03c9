-- title: Profile drift: each robot's own values over what its profiles set
-- One row per value a layered robot sets itself (its own layer) over a value a
-- profile it inherits also sets: a parameter (kind param; names ASCII-case-
-- insensitive), a whole settings table (kind table, what MODULE:ALIAS) or one key
-- setting (kind key, what MODULE:ALIAS [SECTION] KEY; section and key
-- case-insensitive, a missing section the same as an empty one).  change is
-- "overrides" (value: the robot's) or "removes" (the robot drops the parameter
-- or table: value empty).  profile is the most specific profile of the robot's
-- chain that sets the same thing, profile_value its value (empty: that profile
-- removes it).  A robot's own value equal to the profile's is no drift and is
-- not listed.  Not covered (SQL does not parse settings text): a robot's key
-- setting over a key inside a profile's whole table text (nor over a profile's
-- key setting that a more specific profile's whole table shadows: left out, not
-- misreported), and a robot's whole table or table removal over a profile's key
-- settings alone; names are trimmed of spaces only (not tabs).  Compare with
-- "rpdstore explain ROBOT", which says which layer gave any one value.
WITH chain AS (
    SELECT rp.robot_id, rp.profile_id, rp.position AS depth, p.name AS profile
    FROM robot_profile rp
    JOIN profile p ON p.id = rp.profile_id
),
-- A layer's say on each parameter name: its first value, else its removal.
own_param AS (
    SELECT robot_id AS owner, name, value, position, folded FROM (
        SELECT lp.robot_id, lp.name, lp.value, lp.position, lower(lp.name) AS folded,
               row_number() OVER (
                   PARTITION BY lp.robot_id, lower(lp.name)
                   ORDER BY CASE WHEN lp.value IS NULL THEN 1 ELSE 0 END, lp.position, lp.id
               ) AS n
        FROM layer_param lp
        WHERE lp.robot_id IS NOT NULL
    ) x WHERE n = 1
),
profile_param AS (
    SELECT profile_id AS owner, value, folded FROM (
        SELECT lp.profile_id, lp.value, lower(lp.name) AS folded,
               row_number() OVER (
                   PARTITION BY lp.profile_id, lower(lp.name)
                   ORDER BY CASE WHEN lp.value IS NULL THEN 1 ELSE 0 END, lp.position, lp.id
               ) AS n
        FROM layer_param lp
        WHERE lp.profile_id IS NOT NULL
    ) x WHERE n = 1
),
param_hit AS (
    SELECT o.owner AS robot_id, 1 AS kind_order, 'param' AS kind, o.name AS what,
           o.value, o.position, c.profile, pp.value AS profile_value,
           row_number() OVER (PARTITION BY o.owner, o.folded ORDER BY c.depth DESC) AS n
    FROM own_param o
    JOIN chain c ON c.robot_id = o.owner
    JOIN profile_param pp ON pp.owner = c.profile_id AND pp.folded = o.folded
),
-- A layer's say on each whole table: its text, else its removal.
own_table AS (
    SELECT robot_id AS owner, module, alias, config, position FROM (
        SELECT lt.robot_id, lt.module, lt.alias, lt.config, lt.position,
               row_number() OVER (
                   PARTITION BY lt.robot_id, lt.module, lt.alias
                   ORDER BY CASE WHEN lt.config IS NULL THEN 1 ELSE 0 END, lt.position, lt.id
               ) AS n
        FROM layer_table lt
        WHERE lt.robot_id IS NOT NULL
    ) x WHERE n = 1
),
profile_table AS (
    SELECT profile_id AS owner, module, alias, config FROM (
        SELECT lt.profile_id, lt.module, lt.alias, lt.config,
               row_number() OVER (
                   PARTITION BY lt.profile_id, lt.module, lt.alias
                   ORDER BY CASE WHEN lt.config IS NULL THEN 1 ELSE 0 END, lt.position, lt.id
               ) AS n
        FROM layer_table lt
        WHERE lt.profile_id IS NOT NULL
    ) x WHERE n = 1
),
table_hit AS (
    SELECT o.owner AS robot_id, 2 AS kind_order, 'table' AS kind,
           o.module || ':' || o.alias AS what,
           o.config AS value, o.position, c.profile, pt.config AS profile_value,
           row_number() OVER (
               PARTITION BY o.owner, o.module, o.alias ORDER BY c.depth DESC
           ) AS n
    FROM own_table o
    JOIN chain c ON c.robot_id = o.owner
    JOIN profile_table pt
      ON pt.owner = c.profile_id AND pt.module = o.module AND pt.alias = o.alias
),
-- Key settings, as profile set-key replaces them: one per table, section and key.
own_key AS (
    SELECT lk.robot_id AS owner, lk.module, lk.alias, lk.section, lk.key, lk.value,
           lk.position, lower(trim(coalesce(lk.section, ''))) AS fsection,
           lower(trim(lk.key)) AS fkey
    FROM layer_key lk
    WHERE lk.robot_id IS NOT NULL
),
profile_key AS (
    SELECT lk.profile_id AS owner, lk.module, lk.alias, lk.value, lk.position,
           lower(trim(coalesce(lk.section, ''))) AS fsection, lower(trim(lk.key)) AS fkey
    FROM layer_key lk
    WHERE lk.profile_id IS NOT NULL
),
-- The most specific whole table of each robot's chain: keys of profiles below it
-- are shadowed.
whole_at AS (
    SELECT c.robot_id, pt.module, pt.alias, max(c.depth) AS depth
    FROM chain c
    JOIN profile_table pt ON pt.owner = c.profile_id AND pt.config IS NOT NULL
    GROUP BY c.robot_id, pt.module, pt.alias
),
key_hit AS (
    SELECT o.owner AS robot_id, 3 AS kind_order, 'key' AS kind,
           o.module || ':' || o.alias
               || CASE WHEN coalesce(o.section, '') = '' THEN ''
                       ELSE ' [' || o.section || ']' END
               || ' ' || o.key AS what,
           o.value, o.position, c.profile, pk.value AS profile_value,
           row_number() OVER (
               PARTITION BY o.owner, o.position
               ORDER BY c.depth DESC, pk.position DESC
           ) AS n
    FROM own_key o
    JOIN chain c ON c.robot_id = o.owner
    JOIN profile_key pk
      ON pk.owner = c.profile_id AND pk.module = o.module AND pk.alias = o.alias
     AND pk.fsection = o.fsection AND pk.fkey = o.fkey
    LEFT JOIN whole_at w
      ON w.robot_id = o.owner AND w.module = o.module AND w.alias = o.alias
    WHERE w.depth IS NULL OR c.depth >= w.depth
),
hit AS (
    SELECT robot_id, kind_order, kind, what, value, position, profile, profile_value
    FROM param_hit WHERE n = 1
    UNION ALL
    SELECT robot_id, kind_order, kind, what, value, position, profile, profile_value
    FROM table_hit WHERE n = 1
    UNION ALL
    SELECT robot_id, kind_order, kind, what, value, position, profile, profile_value
    FROM key_hit WHERE n = 1
)
SELECT r.name AS robot, h.kind AS kind, h.what AS what,
       CASE WHEN h.value IS NULL THEN 'removes' ELSE 'overrides' END AS change,
       h.value AS value, h.profile AS profile, h.profile_value AS profile_value
FROM hit h
JOIN robot r ON r.id = h.robot_id
WHERE CASE WHEN h.value = h.profile_value THEN 0
           WHEN h.value IS NULL AND h.profile_value IS NULL THEN 0
           ELSE 1 END = 1
ORDER BY r.position, h.kind_order, h.position, h.what
