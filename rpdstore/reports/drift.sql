-- title: Drift: robots whose value of a key differs from the majority of their model
-- param: module   the module, e.g. HAD_GPS
-- param: key   the key, compared ASCII-case-insensitively as MRPT does
-- param: section =   only this [section] (any case); empty: any (the entry on the lowest line)
-- param: model_param = model   the global parameter that names a robot's model
-- Robots are compared with the robots of the same model, alias by alias: the
-- majority value is the one more than half of them hold (a missing key counts as
-- a value).  A robot without the module, or without the model parameter, is not
-- compared; where no value has a majority, every robot of that model and alias is
-- listed as "no majority".
WITH model AS (
    SELECT robot_id, value AS model
    FROM (
        SELECT p.robot_id, p.value,
               row_number() OVER (PARTITION BY p.robot_id ORDER BY p.position) AS n
        FROM global_param p
        WHERE lower(p.name) = lower(CAST(:model_param AS TEXT))
    ) first_match
    WHERE n = 1
),
hit AS (
    SELECT settings_id, value
    FROM (
        SELECT e.settings_id, e.value,
               row_number() OVER (PARTITION BY e.settings_id ORDER BY e.line) AS n
        FROM settings_entry e
        WHERE lower(e.key) = lower(CAST(:key AS TEXT))
          AND (CAST(:section AS TEXT) = '' OR lower(e.section) = lower(CAST(:section AS TEXT)))
    ) first_hit
    WHERE n = 1
),
val AS (
    SELECT s.robot_id, s.alias, m.model, h.value
    FROM module_settings s
    JOIN model m ON m.robot_id = s.robot_id
    LEFT JOIN hit h ON h.settings_id = s.id
    WHERE s.module = :module
),
counts AS (
    SELECT model, alias, value, count(*) AS n,
           CAST(sum(count(*)) OVER (PARTITION BY model, alias) AS INTEGER) AS total
    FROM val GROUP BY model, alias, value
),
majority AS (
    SELECT model, alias, value, n, total FROM counts WHERE 2 * n > total
),
groups AS (
    SELECT DISTINCT model, alias, total FROM counts
)
SELECT r.name AS robot, v.model AS model, v.alias AS alias, v.value AS value,
       mj.value AS majority, mj.n AS agree, g.total AS robots,
       CASE WHEN mj.n IS NULL THEN 'no majority' ELSE 'differs' END AS status
FROM val v
JOIN robot r ON r.id = v.robot_id
JOIN groups g ON g.model = v.model AND g.alias = v.alias
LEFT JOIN majority mj ON mj.model = v.model AND mj.alias = v.alias
WHERE mj.n IS NULL
   OR CASE WHEN v.value = mj.value THEN 0
           WHEN v.value IS NULL AND mj.value IS NULL THEN 0
           ELSE 1 END = 1
ORDER BY v.model, v.alias, r.position
