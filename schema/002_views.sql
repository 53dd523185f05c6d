-- metagrain campaign store, migration 2: the views users query.

-- Each job with a result, its G, its reference G (the mean G of the usable
-- reference-design results of its group: same size, friction, pressure,
-- orientation protocol and solver settings) and G~ = G / G_ref.
CREATE VIEW job_g_tilde AS
WITH ref AS (
    SELECT j.group_key, AVG(r.g_pa) AS g_ref_pa, COUNT(*) AS n_ref
    FROM jobs j JOIN results r ON r.job_id = j.id
    WHERE j.lobes = 0 AND r.usable = 1
    GROUP BY j.group_key
)
SELECT cj.campaign, j.id AS job_id, j.lobes, j.amplitude_r, j.columns, j.rows, j.n_grains,
       j.friction, j.pressure_pa, j.orientation, j.theta_deg, j.seed, j.mode, j.dt_s,
       j.mesh_size_m, j.element_order, j.group_key,
       r.g_pa, ref.g_ref_pa, ref.n_ref, r.g_pa / ref.g_ref_pa AS g_tilde,
       r.fit_r2, r.anisotropy, r.compression_strain, r.max_strain, r.valid, r.usable, r.flags
FROM jobs j
JOIN campaign_jobs cj ON cj.job_id = j.id
JOIN results r ON r.job_id = j.id
LEFT JOIN ref ON ref.group_key = j.group_key;

-- The ensemble per campaign, design, system size and setting (PROTOCOL.md
-- section 6): the mean of G~ over the orientations (uniform angles or random
-- configurations) of usable results, the spread as the sample standard
-- deviation (the error bar) and the standard error of the mean.
CREATE VIEW ensemble AS
SELECT campaign, lobes, amplitude_r, columns, rows, n_grains, friction, pressure_pa,
       orientation, mode, dt_s, mesh_size_m, element_order,
       COUNT(*) AS n,
       AVG(g_tilde) AS g_tilde_mean,
       CASE WHEN COUNT(*) > 1 THEN
           sqrt(MAX(SUM(g_tilde * g_tilde) - COUNT(*) * AVG(g_tilde) * AVG(g_tilde), 0) / (COUNT(*) - 1))
       END AS g_tilde_sd,
       CASE WHEN COUNT(*) > 1 THEN
           sqrt(MAX(SUM(g_tilde * g_tilde) - COUNT(*) * AVG(g_tilde) * AVG(g_tilde), 0) / (COUNT(*) - 1) / COUNT(*))
       END AS g_tilde_sem,
       AVG(g_pa) AS g_mean_pa,
       AVG(anisotropy) AS anisotropy_mean,
       SUM(valid) AS n_valid
FROM job_g_tilde
WHERE usable = 1 AND g_tilde IS NOT NULL
GROUP BY campaign, lobes, amplitude_r, columns, rows, n_grains, friction, pressure_pa,
         orientation, mode, dt_s, mesh_size_m, element_order;

-- Counts by state per campaign.
CREATE VIEW campaign_status AS
SELECT cj.campaign,
       COUNT(*) AS jobs,
       SUM(j.state = 'pending') AS pending,
       SUM(j.state = 'running') AS running,
       SUM(j.state = 'done') AS done,
       SUM(j.state = 'failed') AS failed
FROM campaign_jobs cj JOIN jobs j ON j.id = cj.job_id
GROUP BY cj.campaign;
