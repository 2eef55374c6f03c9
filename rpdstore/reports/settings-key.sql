-- title: One settings key across the fleet (e.g. every GPS baud rate)
-- param: module   the module, e.g. HAD_GPS (as spelled in the table names)
-- param: key   the key, compared ASCII-case-insensitively as MRPT does
-- param: section =   only this [section] (any case); empty: every section
-- One row per robot and alias whose settings hold the key, as MRPT reads it.
SELECT e.robot AS robot, e.alias AS alias, e.section AS section, e.key AS key,
       e.value AS value, e.value_num AS value_num
FROM v_settings e
JOIN robot r ON r.name = e.robot
WHERE e.module = :module
  AND lower(e.key) = lower(CAST(:key AS TEXT))
  AND (CAST(:section AS TEXT) = '' OR lower(e.section) = lower(CAST(:section AS TEXT)))
ORDER BY r.position, e.alias, e.line
