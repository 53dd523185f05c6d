-- metagrain campaign store, migration 4: sweep points that are one simulation.
--
-- A uniform angle is reduced modulo the design's symmetry period 360 / N_lobe
-- (a grain at theta + 360 / N_lobe is the same grain, placed with the same
-- rotated mesh: the same simulation, the same job). A campaign's angles a
-- period apart are then one job standing for several of its sweep points:
-- `weight` counts them (campaign 1's 30 angles of N_lobe = 4 are 15 jobs of
-- weight 2). The ensemble weights each job so, and gives exactly the numbers
-- of running every listed angle: n is the number of sweep points (30),
-- n_jobs the number of distinct simulations. Memberships planned before this
-- migration stand for one sweep point each.

ALTER TABLE campaign_jobs ADD COLUMN weight INTEGER NOT NULL DEFAULT 1 CHECK (weight >= 1);

DROP VIEW ensemble;
DROP VIEW job_g_tilde;

-- Each job with a result, its G, its reference G (the mean G of the usable
-- reference-design results of its group: same size, friction, pressure,
-- orientation protocol and solver settings) and G~ = G / G_ref; `weight`:
-- the campaign's sweep points the job stands for.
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
       r.fit_r2, r.anisotropy, r.compression_strain, r.max_strain, r.valid, r.usable, r.flags,
       cj.weight
FROM jobs j
JOIN campaign_jobs cj ON cj.job_id = j.id
JOIN results r ON r.job_id = j.id
LEFT JOIN ref ON ref.group_key = j.group_key;

-- The ensemble per campaign, design, system size and setting (PROTOCOL.md
-- section 6): over the sweep points (uniform angles or random
-- configurations) of usable results, each job counted `weight` times: the
-- mean of G~, the spread as the sample standard deviation (the error bar)
-- and the standard error of the mean; n sweep points, n_jobs simulations.
CREATE VIEW ensemble AS
SELECT campaign, lobes, amplitude_r, columns, rows, n_grains, friction, pressure_pa,
       orientation, mode, dt_s, mesh_size_m, element_order,
       SUM(weight) AS n,
       COUNT(*) AS n_jobs,
       SUM(weight * g_tilde) / SUM(weight) AS g_tilde_mean,
       CASE WHEN SUM(weight) > 1 THEN
           sqrt(MAX(SUM(weight * g_tilde * g_tilde) - SUM(weight * g_tilde) * SUM(weight * g_tilde) / SUM(weight), 0)
                / (SUM(weight) - 1))
       END AS g_tilde_sd,
       CASE WHEN SUM(weight) > 1 THEN
           sqrt(MAX(SUM(weight * g_tilde * g_tilde) - SUM(weight * g_tilde) * SUM(weight * g_tilde) / SUM(weight), 0)
                / (SUM(weight) - 1) / SUM(weight))
       END AS g_tilde_sem,
       SUM(weight * g_pa) / SUM(weight) AS g_mean_pa,
       SUM(weight * anisotropy) / SUM(weight) AS anisotropy_mean,
       SUM(weight * valid) AS n_valid
FROM job_g_tilde
WHERE usable = 1 AND g_tilde IS NOT NULL
GROUP BY campaign, lobes, amplitude_r, columns, rows, n_grains, friction, pressure_pa,
         orientation, mode, dt_s, mesh_size_m, element_order;
